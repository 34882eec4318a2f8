"""Small helpers every layer may use: value checks, signal handling, output folders."""
