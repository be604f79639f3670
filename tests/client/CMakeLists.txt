# tests for client
