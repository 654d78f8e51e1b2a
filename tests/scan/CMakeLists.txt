# tests of the scan stage
