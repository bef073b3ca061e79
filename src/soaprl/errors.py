"""The one exception type the CLI turns into a one-line error and a non-zero exit."""


class SoaprlError(ValueError):
    """Bad input or an unusable artifact, explained in one line for the user."""
