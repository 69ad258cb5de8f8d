"""The package version (one place: the root package, the folder records and the caches read it)."""

__version__ = "0.1.0"
