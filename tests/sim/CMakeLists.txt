# tests of the sim stage
