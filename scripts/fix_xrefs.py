"""Turn the Sphinx roles of the docstrings (``:func:`x```, ``:class:`~a.B```) into the site's form.

The site is mkdocstrings, which renders Markdown, not reStructuredText: a role shows raw. The
one convention of this code base (docs/api.md says it too):

- a name the site renders (an object of a ``::: path`` line of docs/*.md, or a documented
  member of one) is an autorefs cross-reference, ``[`Task`][soaprl.task.Task]``;
- any other name is plain code, ``` `Task` ```; so is every role in a comment or a string
  that is not a docstring.

The text shown is the role's (``~`` keeps the last component only, as in Sphinx). Names are
resolved statically with griffe (no soaprl code runs): in the enclosing class, the module,
its parent packages, or as a full path; the link names the object's canonical path.
Idempotent: nothing is left to convert the second time. A docstring line the conversion
makes longer than the lint limit passes its last words on to the next line of its paragraph
(Markdown joins the lines again).

    python scripts/fix_xrefs.py          # rewrite src/soaprl in place; lists what changed
    python scripts/fix_xrefs.py --check  # exit 1 if any role is left (changes nothing)
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGE = "soaprl"
LINE_LIMIT = 110  # pyproject's [tool.ruff] line-length
#: A Sphinx role: :func:`x`, :py:class:`~a.B`, :meth:`title <target>`.
ROLE = re.compile(r":(?:py:)?(?P<kind>func|class|mod|meth|attr|data|exc|obj|const|ref|term):"
                  r"`(?P<text>[^`]+)`")


def rendered_paths(package) -> set[str]:  # noqa: ANN001
    """Paths autorefs knows: every ``::: path`` of the docs and its documented public members."""
    out: set[str] = set()
    for page in sorted((ROOT / "docs").rglob("*.md")):
        for line in page.read_text().splitlines():
            if line.startswith("::: "):
                path = line.split()[1]
                obj = _lookup(package, path)
                if obj is None:
                    continue
                obj = _target(obj)
                out.add(path)
                out.add(obj.path)
                out.update(_members(obj))
    return out


def _members(obj) -> set[str]:  # noqa: ANN001
    # mkdocstrings' defaults here: public members (filters "!^_") that have a docstring.
    out = set()
    if not (obj.is_class or obj.is_module):
        return out
    for name, member in obj.members.items():
        if name.startswith("_") or member.is_alias:
            continue
        if member.docstring is not None:
            out.add(member.path)
            out.update(_members(member))
    return out


def _lookup(package, path: str):  # noqa: ANN001, ANN202
    if path == PACKAGE:
        return package
    if not path.startswith(PACKAGE + "."):
        return None
    try:
        return package[path[len(PACKAGE) + 1:]]
    except (KeyError, ValueError):
        return None
    except Exception:  # griffe's alias errors (a name imported from outside)
        return None


def _target(obj):  # noqa: ANN001, ANN202
    while obj is not None and obj.is_alias:
        try:
            obj = obj.final_target
        except Exception:  # an alias to something outside the package
            return None
    return obj


def resolve(package, module: str, cls: str | None, target: str, kind: str = "obj") -> str | None:  # noqa: ANN001
    """The canonical path of ``target`` as written in ``module`` (inside class ``cls``), or None.

    A function or class role that finds a module of the same name (``soaprl.gym_task``, the
    module) means the function in it (``soaprl.gym_task.gym_task``).
    """
    target = target.lstrip("~")
    relative = target.startswith(".")
    target = target.lstrip(".")
    scopes = []
    if cls:
        scopes.append(cls)
    parts = module.split(".")
    scopes += [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
    candidates = [target] if target.startswith(PACKAGE + ".") or target == PACKAGE else []
    candidates += [f"{scope}.{target}" for scope in scopes]
    if relative:
        candidates = [f"{scope}.{target}" for scope in scopes]
    for path in candidates:
        obj = _target(_lookup(package, path))
        if obj is None:
            continue
        if obj.is_module and kind != "mod":
            inner = _target(obj.members.get(obj.name)) if obj.name in obj.members else None
            if inner is not None:
                return inner.path
        return obj.path
    return None


def _docstring_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                lines.update(range(body[0].lineno, body[0].end_lineno + 1))
        # Attribute docstrings: a string right after an assignment (griffe renders them).
        if hasattr(node, "body") and isinstance(node.body, list):
            for prev, stmt in zip(node.body, node.body[1:], strict=False):
                if isinstance(prev, ast.Assign | ast.AnnAssign) and isinstance(stmt, ast.Expr) \
                        and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str):
                    lines.update(range(stmt.lineno, stmt.end_lineno + 1))
    return lines


def _classes(tree: ast.AST, module: str) -> list[tuple[int, int, str]]:
    out = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                path = f"{prefix}.{child.name}"
                out.append((child.lineno, child.end_lineno or child.lineno, path))
                visit(child, path)
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            else:
                visit(child, prefix)

    visit(tree, module)
    return out


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _shown(text: str) -> tuple[str, str]:
    """(text shown, target) of a role's content: ``title <target>``, ``~a.b``, ``a.b``."""
    m = re.fullmatch(r"(.*?)\s*<([^>]+)>", text)
    if m:
        return m.group(1), m.group(2)
    if text.startswith("~"):
        return text.lstrip("~").rsplit(".", 1)[-1], text
    return text.lstrip("."), text


def convert(source: str, module: str, package, rendered: set[str]) -> tuple[str, int]:  # noqa: ANN001
    """``source`` with every role converted, and how many there were."""
    tree = ast.parse(source)
    in_docstring = _docstring_lines(tree)
    classes = _classes(tree, module)
    lines = source.splitlines(keepends=True)
    count = 0
    grown = []
    for i, line in enumerate(lines):
        if not ROLE.search(line):
            continue
        lineno = i + 1
        enclosing = [c for c in classes if c[0] <= lineno <= c[1]]
        cls = max(enclosing, key=lambda c: c[0])[2] if enclosing else None

        def replace(m: re.Match, lineno: int = lineno, cls: str | None = cls) -> str:
            shown, target = _shown(m.group("text"))
            kind = m.group("kind")
            path = resolve(package, module, cls, target, kind) if kind not in ("ref", "term") else None
            if lineno in in_docstring and path is not None and path in rendered:
                return f"[`{shown}`][{path}]"
            return f"`{shown}`"

        new, n = ROLE.subn(replace, line)
        count += n
        lines[i] = new
        if lineno in in_docstring and len(new.rstrip("\n")) > max(LINE_LIMIT, len(line.rstrip("\n"))):
            grown.append(i)
    # From the last line up: a carry-over only changes the lines after it.
    for i in reversed(grown):
        _carry_over(lines, i)
    return "".join(lines), count


#: Lines that start a block of their own (words never move onto them).
_BLOCK_START = ('"""', "'" * 3, "- ", "* ", ">>>", "```", "|")
#: A Google-style item ("name: text", "name (type): text"); it continues one level deeper.
_ITEM = re.compile(r"\s+\*{0,2}[a-z_]\w*( \([^)]*\))?: \S")


def _is_continuation(line: str, indent: int) -> bool:
    """Whether ``line`` goes on the paragraph of a line at ``indent`` (so words may move to it)."""
    text = line.strip()
    if not text or text.startswith(_BLOCK_START) or text.endswith(":") or _ITEM.match(line):
        return False
    return len(line) - len(line.lstrip()) == indent


def _carry_over(lines: list[str], i: int) -> None:
    """Move the words past the limit of line ``i`` to the start of the next line of its
    paragraph (or onto a new line), down the paragraph as far as needed."""
    while i < len(lines):
        body = lines[i].rstrip("\n")
        if len(body) <= LINE_LIMIT:
            return
        cut = _break_at(body, LINE_LIMIT)
        if cut is None:
            return
        head, tail = body[:cut].rstrip(), body[cut:].strip()
        indent = len(body) - len(body.lstrip())
        deeper = indent + 4 if _ITEM.match(body) else indent
        lines[i] = head + "\n"
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if nxt and _is_continuation(nxt, deeper) and not tail.endswith(('"""', "'" * 3)):
            lines[i + 1] = " " * deeper + tail + " " + nxt.lstrip()
        else:
            lines.insert(i + 1, " " * deeper + tail + "\n")
        i += 1


def _break_at(text: str, limit: int) -> int | None:
    inside = False
    best = None
    for j, ch in enumerate(text[: limit + 1]):
        if ch == "`":
            inside = not inside
        elif ch == " " and not inside and j > len(text) - len(text.lstrip()) and j <= limit:
            before = text[:j]
            if before.count("[") == before.count("]"):  # not inside a [text][target] link
                best = j
    return best


def main(argv: list[str] | None = None) -> int:
    """Convert (or, with ``--check``, count) the roles under src/soaprl."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report roles left; exit 1 if any")
    args = parser.parse_args(argv)
    import griffe

    package = griffe.load(PACKAGE, search_paths=[str(SRC)], resolve_aliases=False)
    rendered = rendered_paths(package)
    total = 0
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        source = path.read_text()
        if not ROLE.search(source):
            continue
        new, n = convert(source, _module_name(path), package, rendered)
        total += n
        print(f"{path.relative_to(ROOT)}: {n} roles")
        if not args.check and new != source:
            path.write_text(new)
    verb = "left" if args.check else "converted"
    print(f"{total} roles {verb}")
    return 1 if args.check and total else 0


if __name__ == "__main__":
    sys.exit(main())
