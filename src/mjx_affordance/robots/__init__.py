"""The package's robots, a folder each with the same file names (``types.py`` lists them)."""
