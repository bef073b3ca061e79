"""soaprl: teach a robot with corrective feedback (COACH) and learn its objective (SOAP)."""

from soaprl._version import __version__

__all__ = ["__version__"]
