"""The package's version (pyproject.toml's), in a room of its own: the run directories and
weights files that stages below the package's face write record it."""

__version__ = "0.1.0"
