# tests of the lfd stage
