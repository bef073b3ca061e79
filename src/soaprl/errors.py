"""The one exception type the CLI turns into a one-line error and a non-zero exit."""


class SoaprlError(ValueError):
    """Bad input or an unusable artifact, explained in one line for the user.

    The message is kept on one line whatever it quotes (SQLite and TOML reasons may span
    several): runs of whitespace, newlines included, become one space.
    """

    def __init__(self, message: object = "", *args: object) -> None:
        super().__init__(" ".join(str(message).split()), *args)


def refuse_newer(path: object, what: str, version: object, readable: int) -> None:
    """Refuse a file whose ``what`` version is missing or newer than the ``readable`` one.

    ``version`` may be an int or the decimal text an SQLite meta table holds.
    """
    if isinstance(version, str) and version.isdecimal():
        version = int(version)
    if not isinstance(version, int) or isinstance(version, bool):
        raise SoaprlError(f"{path}: no valid {what} version (found {version!r})")
    if version > readable:
        raise SoaprlError(
            f"{path}: {what} version {version} is newer than this soaprl reads ({readable}); "
            "upgrade soaprl"
        )
