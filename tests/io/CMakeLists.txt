# tests of the io stage
