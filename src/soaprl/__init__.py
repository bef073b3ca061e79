"""soaprl: teach a robot with corrective feedback (COACH) and learn its objective (SOAP)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("soaprl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"

__all__ = ["__version__"]
