"""The package version (one place; the package root, the project runner and the audit read it)."""

__version__ = "0.1.0"
