"""The `soaprl` command-line app; each module here adds its commands to `app`.

Conventions every command follows: bad input raises [`soaprl.errors.SoaprlError`][soaprl.errors.SoaprlError]
(turned into one line on stderr and exit code 2 by `soaprl.cli.main`); progress goes to
stderr; ``--json`` prints exactly one JSON object on stdout and nothing else there.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import typer
from rich.console import Console

app = typer.Typer(
    name="soaprl",
    help="Teach robots with corrective feedback and learn the teacher's objective (SOAP).",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

def _print_version(value: bool) -> None:
    if value:
        from soaprl._version import __version__

        typer.echo(f"soaprl {__version__}")
        from soaprl.rl.simd_target import describe

        typer.echo(describe())
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Teach robots with corrective feedback and learn the teacher's objective (SOAP)."""


#: Progress and human-readable messages go to stderr so stdout stays clean for --json.
err_console = Console(stderr=True, highlight=False, soft_wrap=True)
out_console = Console(highlight=False, soft_wrap=True)


#: The real stdout while ``--json`` is on (`soaprl.cli.host.json_stdout`): everything else
#: printed meanwhile (a task function's own print) goes to stderr, so stdout stays one object.
json_out: Any = None


def emit(summary: dict[str, Any], as_json: bool, human: str) -> None:
    """Print ``summary`` as one JSON object (``--json``) or the ``human`` text."""
    if as_json:
        out = json_out or sys.stdout
        out.write(json.dumps(summary, allow_nan=False) + "\n")
        out.flush()
    else:
        out_console.print(human)


def parse_floats(text: str, n: int | None, what: str) -> list[float]:
    """Parse 'a,b,c' into floats, checking the count and finiteness."""
    import math

    from soaprl.errors import SoaprlError

    try:
        values = [float(v) for v in text.split(",") if v.strip() != ""]
    except ValueError:
        raise SoaprlError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if n is not None and len(values) != n:
        raise SoaprlError(f"{what} needs {n} comma-separated numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise SoaprlError(f"{what} must be finite, got {text!r}")
    return values
