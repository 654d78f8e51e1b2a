# tests of the imaging stage
