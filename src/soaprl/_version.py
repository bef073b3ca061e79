"""The package version: the one source (pyproject.toml reads it from here)."""

# A development version between releases: results made by this code say so (issue 26: every
# report of the post-0.2.0 code had been stamped "0.2.0").
__version__ = "0.3.0.dev0"
