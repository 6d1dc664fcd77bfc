"""The version of qlearn, in a module of its own: run records name it without importing the package's API."""

__version__ = "0.1.0"
