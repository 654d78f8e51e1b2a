# tests of the control stage
