# tests for eval
