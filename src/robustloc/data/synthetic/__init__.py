"""The built-in synthetic driving world."""
