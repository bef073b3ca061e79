"""Entry point of the `soaprl` command: one-line errors, never a traceback, for bad input."""

from __future__ import annotations

import importlib
import sys

import typer

from soaprl.cli import app
from soaprl.errors import SoaprlError

#: Command modules; each registers its commands on import.
COMMAND_MODULES = ("teach", "inspect", "learn", "train", "reproduce", "demo")


def _load_commands() -> None:
    for name in COMMAND_MODULES:
        try:
            importlib.import_module(f"soaprl.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"soaprl.cli.{name}":
                raise


def _kind(exc: BaseException) -> str | None:
    # Typer may vendor its own click, so match click's exception classes by name.
    names = {cls.__name__ for cls in type(exc).__mro__}
    for kind in ("Exit", "Abort", "ClickException"):
        if kind in names:
            return kind
    return None


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; exits 0 on success, 2 on bad input, 130 on Ctrl-C."""
    _load_commands()
    command = typer.main.get_command(app)
    try:
        rv = command.main(args=argv, prog_name="soaprl", standalone_mode=False)
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted; finished episodes and runs are kept", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:
        kind = _kind(exc)
        if kind == "Exit":
            sys.exit(getattr(exc, "exit_code", 0))
        if kind == "Abort":
            print("error: aborted", file=sys.stderr)
            sys.exit(130)
        if kind == "ClickException":
            message = exc.format_message().splitlines()[0]  # type: ignore[attr-defined]
            print(f"error: {message}", file=sys.stderr)
            sys.exit(getattr(exc, "exit_code", 2) or 2)
        raise
    sys.exit(rv if isinstance(rv, int) else 0)
