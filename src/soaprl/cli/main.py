"""Entry point of the `soaprl` command: one-line errors, never a traceback, for bad input."""

from __future__ import annotations

import contextlib
import importlib
import os
import re
import sys
import warnings

import typer

from soaprl.cli import app, host, interrupt
from soaprl.errors import SoaprlError

#: Command modules; each registers its commands on import.
COMMAND_MODULES = ("teach", "inspect", "learn", "train", "reproduce", "demo", "tasks", "export",
                   "serve")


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


#: Plain names of typer's type labels, for options given no metavar.
_PLAIN_TYPES = {"<int>": "N", "<float>": "X", "<path>": "PATH", "<str>": "TEXT",
                "<list[str]>": "TEXT", "<list[Path]>": "PATH", "<list[int]>": "N",
                "<list[float]>": "X"}


def _plain_help(command: object) -> None:
    """Help in plain words: ``TASK``, not ``{task}`` and ``TASK <str>``.

    Typer labels every argument with its Python type and braces required ones in the usage
    line; arguments show their metavar alone here, and options without a metavar a plain
    placeholder (N, X, PATH, TEXT) instead of ``<int>``, ``<list[str]>``...
    """
    for sub in getattr(command, "commands", {}).values():
        _plain_help(sub)
    for param in getattr(command, "params", []):
        if param.param_type_name == "argument":
            label = (param.metavar or param.name.upper()) + ("..." if param.nargs != 1 else "")
            usage = label if param.required else f"[{label}]"
            param.display_type_rich = lambda ctx: None  # type: ignore[method-assign]
            param._usage_display_name = lambda usage=usage: usage  # type: ignore[method-assign]
            param._rich_display_name = lambda label=label: label  # type: ignore[method-assign]
        elif param.param_type_name == "option" and param.metavar is None and hasattr(param, "display_type"):
            original = param.display_type

            def plain(ctx: object, original: object = original) -> str | None:
                shown = original(ctx)  # type: ignore[operator]
                return _PLAIN_TYPES.get(shown, shown)

            param.display_type_rich = plain  # type: ignore[method-assign]


#: An option's metavar that names a file (``REWARD.json``, ``SESSION.db|POLICY.json``).
_FILE_METAVAR = re.compile(r"^[A-Z][A-Z_]*\.[a-z]+\b")


def _refuse_folder_names(command: object, args: list[str]) -> None:
    """Refuse a file option's value that ends with ``/``: it names a folder, not a file.

    The commands get it as a ``Path``, which drops the slash (``out.json/`` would be written
    as the file ``out.json``); checked here, on the text typed. A file option is one whose
    metavar names a file (``REWARD.json``, ``RESULTS.db``, ``FILE.png``).
    """
    sub = getattr(command, "commands", {}).get(args[0]) if args else None
    files = {opt: p.metavar for p in getattr(sub, "params", [])
             if p.param_type_name == "option" and p.metavar and _FILE_METAVAR.match(p.metavar)
             for opt in p.opts}
    rest = iter(args[1:])
    for arg in rest:
        opt, eq, value = arg.partition("=")
        if opt not in files:
            continue
        if not eq:
            value = next(rest, "")
        if value.endswith(("/", os.sep)) and not value.startswith("-"):
            raise SoaprlError(f"{opt} {value}: ends with '/', which names a folder; {opt} takes a file "
                              f"({files[opt]})")


#: True when `run` is the process's entry point (not a call from Python or a test).
_OWN_PROCESS = False


def _interrupted() -> None:
    """Ctrl-C: one line saying what is kept and how to go on, exit 130 (SIGTERM: 143)."""
    print(f"interrupted: {interrupt.note()}", file=sys.stderr)
    code = interrupt.exit_code()
    if _OWN_PROCESS:
        _exit_now(code)
    sys.exit(code)


def _exit_now(code: int) -> None:
    """Clean up (streams, atexit: pools, semaphores) and end the process with ``code``.

    CPython remembers a KeyboardInterrupt that ended any exec'd string (a dataclass being
    built while Ctrl-C came) and then ends the process by SIGINT (-2) whatever sys.exit says;
    only the command's own process (``run``) may end this way.
    """
    import atexit
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    atexit._run_exitfuncs()
    os._exit(code)


def run() -> None:
    """The ``soaprl`` command's entry point: `main` as the process itself."""
    global _OWN_PROCESS
    _OWN_PROCESS = True
    main()


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; exits 0 on success, 2 on bad input, 130 on Ctrl-C (143 on SIGTERM).

    Called from Python (a test, a notebook, a script embedding the CLI) it leaves the host
    process as it found it (`soaprl.cli.host`): signal handlers, umask, working directory,
    environment, warnings filters, logging. Only as the process's own entry point (`run`)
    does it keep recording a late Ctrl-C while the process shuts down.
    """
    with host.kept_as_found(signals=not _OWN_PROCESS):
        _main(argv)


def _one_line_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                      file: object = None, line: str | None = None) -> None:
    """A warning as one line on stderr (numpy's RuntimeWarnings print their source line too)."""
    text = " ".join(str(message).split())
    print(f"warning: {text} ({category.__name__})", file=sys.stderr)


def _main(argv: list[str] | None) -> None:
    # Restored on return with the filters (`host.kept_as_found` saves both).
    warnings.showwarning = _one_line_warning
    interrupt.set_note(None)
    interrupt.watch_ctrl_c()
    try:  # Ctrl-C (or SIGTERM) while the commands still import: one line too
        _load_commands()
        command = typer.main.get_command(app)
        _plain_help(command)
    except KeyboardInterrupt:
        _interrupted()
    args = sys.argv[1:] if argv is None else list(argv)
    if not args:
        # `soaprl` alone: the command list on stdout, as `soaprl --help` prints it.
        args = ["--help"]
    try:
        _refuse_folder_names(command, args)
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    quiet = host.json_stdout() if "--json" in args and "--help" not in args else contextlib.nullcontext()
    try:
        with quiet:
            rv = command.main(args=args, prog_name="soaprl", standalone_mode=False)
    except SoaprlError as exc:
        # One line, whatever the message holds (a library's multi-line reason included).
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        _interrupted()
    except OSError as exc:
        # The machine said no (disk full, permission, a name too long) where no command
        # checked first: still one line naming the file.
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:
        kind = _kind(exc)
        if kind == "Exit" and isinstance(exc.__cause__, KeyboardInterrupt):
            _interrupted()  # typer turns Ctrl-C into Exit(130) before it reaches us
        if kind == "Exit":
            sys.exit(getattr(exc, "exit_code", 0))
        if kind == "Abort":
            if isinstance(exc.__cause__, KeyboardInterrupt | EOFError):
                _interrupted()
            print("error: aborted", file=sys.stderr)
            sys.exit(130)
        if kind == "ClickException":
            message = exc.format_message().splitlines()[0]  # type: ignore[attr-defined]
            print(f"error: {message}", file=sys.stderr)
            sys.exit(getattr(exc, "exit_code", 2) or 2)
        raise
    if interrupt.received() or rv == 130:
        # typer returned Ctrl-C's exit code 130 instead of raising: after a real Ctrl-C, and
        # after a KeyboardInterrupt a task's own code raised (an interruption too).
        _interrupted()
    code = rv if isinstance(rv, int) else 0
    if _OWN_PROCESS:
        # Done: a Ctrl-C from now on (interpreter shutdown, atexit clean-up) is recorded, not
        # raised, so it cannot end the process by SIGINT (-2) half-way through the clean-up.
        # Only the command's own process: a host calling `main` gets its handlers back.
        interrupt.hold()
        if interrupt.received():
            _exit_now(code)  # the command finished although a Ctrl-C came too late to stop it
    sys.exit(code)
