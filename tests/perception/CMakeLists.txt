# tests of the perception stage
