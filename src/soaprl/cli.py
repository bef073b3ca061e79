"""Entry point of the `soaprl` command: one-line errors, never a traceback, for bad input."""

from __future__ import annotations

import importlib
import sys

import click
import typer

from soaprl.commands import app
from soaprl.errors import SoaprlError

#: Command modules; each registers its commands on import.
COMMAND_MODULES = ("teach", "inspect", "learn", "train", "reproduce", "demo")


def _load_commands() -> None:
    for name in COMMAND_MODULES:
        try:
            importlib.import_module(f"soaprl.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"soaprl.commands.{name}":
                raise


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; exits 0 on success, 2 on bad input, 130 on Ctrl-C."""
    _load_commands()
    command = typer.main.get_command(app)
    try:
        rv = command.main(args=argv, prog_name="soaprl", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code or 2)
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except SoaprlError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("error: interrupted; finished episodes and runs are kept", err=True)
        sys.exit(130)
    sys.exit(rv if isinstance(rv, int) else 0)
