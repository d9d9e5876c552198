"""The package version (one place: ``__init__`` and the run marker read it)."""

__version__ = "0.2.0"
