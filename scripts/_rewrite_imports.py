"""Rewrite the old import paths of moved modules (``prru_pin._aliases.ALIASES``) to the new ones.

Usage::

    python scripts/_rewrite_imports.py [--check] [PATH ...]

PATH: files or folders (default: ``prru_pin tests scripts docs`` under the repository root).
``--check`` changes nothing and exits 1 when something would change (a CI check that no old path
is left). Every ``.py``, ``.md``, ``.rst`` and ``.txt`` file is read; what is rewritten:

- in Python, ``from`` imports whose module is an old path, absolute (``from prru_pin.io import
  x``) or relative (``from .io import x`` in ``prru_pin/cli.py``, ``from ..io import x`` in
  ``prru_pin/calibration/report.py``), keeping the relative form; the names that moved to
  another module than the old one's (:data:`NAME_MOVES`) get their own statement; ``from
  prru_pin import io`` becomes ``from prru_pin.formats import measurements as io``;
- everywhere else, a dotted ``prru_pin.<old>`` (``import prru_pin.sdf``, ``:mod:`prru_pin.sdf```
  in a docstring, comment or document), with a moved name after it (``prru_pin.io.urdf_string``)
  to that name's module; but not inside a Python string literal that is not a docstring (a
  message, the comment a writer puts in its output, ``find_spec("prru_pin.mjcf_export")``): that
  is data, and the old names keep resolving (the aliases).

The aliases module itself and its test are never rewritten: they name the old paths on purpose.
The rewritten files' imports are sorted with ``ruff check --select I --fix`` when ruff is found
beside the Python running this (``--no-ruff``: not). The table is read from
``prru_pin/_aliases.py`` with ``ast``, without importing the package.
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import shutil
import subprocess
import sys
import tokenize
from collections.abc import Iterator, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PATHS = ("prru_pin", "tests", "scripts", "docs")
SUFFIXES = frozenset({".py", ".md", ".rst", ".txt"})
#: Files that name the old paths on purpose (relative to the repository root).
KEEP = frozenset({"prru_pin/_aliases.py", "tests/test_aliases.py", "scripts/_rewrite_imports.py"})
#: Old module -> {name: the new module it is defined in}, for the names an old module held that
#: now live in another module than the old module's alias (which still re-exports them).
NAME_MOVES: dict[str, dict[str, str]] = {
    "io": {"urdf_string": "formats.urdf", "write_urdf": "formats.urdf"},
}
LINE = 100  # the longest import line written on one line (ruff's line length)


def read_aliases(path: Path = ROOT / "prru_pin" / "_aliases.py") -> dict[str, str]:
    """The ``ALIASES`` dictionary of the aliases module, read with ``ast``."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
        if isinstance(target, ast.Name) and target.id == "ALIASES" and node.value is not None:
            value = ast.literal_eval(node.value)
            if isinstance(value, dict):
                return {str(k): str(v) for k, v in value.items()}
    raise SystemExit(f"{path}: no ALIASES dictionary")


def _package_of(path: Path, root: Path) -> list[str] | None:
    """The dotted package a file of prru_pin/ lives in (["prru_pin", "calibration"]), else None."""
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        return None
    if rel.parts[:1] != ("prru_pin",):
        return None
    parts = list(rel.with_suffix("").parts)
    return parts[:-1]  # a module's package; for an __init__, the package itself


def _absolute(node: ast.ImportFrom, package: list[str] | None) -> str | None:
    """The absolute module of a ``from`` import, or None (a relative import outside prru_pin/)."""
    if not node.level:
        return node.module
    if package is None or node.level > len(package):
        return None
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def _statement(indent: str, module: str, names: list[str]) -> str:
    line = f"{indent}from {module} import {', '.join(names)}"
    if len(line) <= LINE:
        return line
    inner = "".join(f"{indent}    {name},\n" for name in names)
    return f"{indent}from {module} import (\n{inner}{indent})"


def _spell(new: str, node: ast.ImportFrom, package: list[str] | None) -> str:
    """A module (dotted, relative to prru_pin; "" for prru_pin) spelt as the old import spelt its
    module: absolute, or relative with the dots that climb from the file's package to prru_pin."""
    if not node.level or package is None:
        return ".".join(["prru_pin", *([new] if new else [])])
    return "." * len(package) + new


def _alias_text(alias: ast.alias) -> str:
    return alias.name + (f" as {alias.asname}" if alias.asname else "")


def _rewrite_from(
    node: ast.ImportFrom, package: list[str] | None, aliases: Mapping[str, str], indent: str
) -> str | None:
    """The replacement text of one ``from`` import, or None when it names no old path."""
    module = _absolute(node, package)
    if module is None or not module.startswith("prru_pin"):
        return None
    old = module.removeprefix("prru_pin").removeprefix(".")
    if old in aliases:
        groups: dict[str, list[str]] = {}
        for alias in node.names:
            new = NAME_MOVES.get(old, {}).get(alias.name, aliases[old])
            groups.setdefault(new, []).append(_alias_text(alias))
        lines = [
            _statement(indent, _spell(new, node, package), names) for new, names in groups.items()
        ]
        return "\n".join(lines).removeprefix(indent)
    if old == "" and any(a.name in aliases for a in node.names):  # from prru_pin import io
        lines, rest = [], []
        for alias in node.names:
            if alias.name not in aliases:
                rest.append(_alias_text(alias))
                continue
            parent, _, leaf = aliases[alias.name].rpartition(".")
            bound = alias.asname or alias.name
            text = leaf if leaf == bound else f"{leaf} as {bound}"
            lines.append(_statement(indent, _spell(parent, node, package), [text]))
        if rest:
            lines.insert(0, _statement(indent, _spell("", node, package), rest))
        return "\n".join(lines).removeprefix(indent)
    return None


def _rewrite_python(text: str, package: list[str] | None, aliases: Mapping[str, str]) -> str:
    """Rewrite the ``from`` imports of one Python source (statement by statement, bottom up)."""
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return text
    lines = text.splitlines(keepends=True)
    edits = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        indent = lines[node.lineno - 1][: node.col_offset]
        new = _rewrite_from(node, package, aliases, indent)
        if new is not None:
            edits.append((node.lineno, node.col_offset, node.end_lineno, node.end_col_offset, new))
    for lineno, col, end_lineno, end_col, new in sorted(edits, reverse=True):
        head = lines[lineno - 1][:col]
        tail = lines[end_lineno - 1][end_col:]
        lines[lineno - 1 : end_lineno] = [head + new + tail]
    return "".join(lines)


def dotted_pattern(aliases: Mapping[str, str]) -> re.Pattern[str]:
    names = "|".join(sorted(map(re.escape, aliases), key=len, reverse=True))
    return re.compile(rf"(?<![\w.])prru_pin\.({names})(?![\w])(\.(\w+))?")


def code_strings(text: str) -> list[tuple[int, int]]:
    """(start, end) offsets of the string literals of a Python source that are not docstrings.

    Those are data (a message, the comment a writer puts in its output, a name looked up at run
    time): rewriting them would change what the program does, and the old names still resolve.
    """
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return []
    docs = {
        node.value.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
    }
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    # Python 3.12 tokenizes an f-string as FSTRING_START .. FSTRING_END (PEP 701), not as one
    # STRING: the span runs from its start token to its end token, as one literal
    fstring_start = getattr(tokenize, "FSTRING_START", None)
    fstring_end = getattr(tokenize, "FSTRING_END", None)
    spans, opened = [], []
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        (r0, c0), (r1, c1) = tok.start, tok.end
        if tok.type == fstring_start:
            opened.append(starts[r0 - 1] + c0)
        elif tok.type == fstring_end and opened:
            begin = opened.pop()
            if not opened:  # an f-string nested in another one is inside the outer span
                spans.append((begin, starts[r1 - 1] + c1))
        elif tok.type == tokenize.STRING and tok.start[0] not in docs and not opened:
            spans.append((starts[r0 - 1] + c0, starts[r1 - 1] + c1))
    return spans


def rewrite_text(text: str, path: Path, aliases: Mapping[str, str], root: Path = ROOT) -> str:
    """The file's text with every old path rewritten (``from`` imports first, then dotted names;
    in Python, not inside string literals other than docstrings)."""
    protected: list[tuple[int, int]] = []
    if path.suffix == ".py":
        text = _rewrite_python(text, _package_of(path, root), aliases)
        protected = code_strings(text)
    pattern = dotted_pattern(aliases)

    def dotted(match: re.Match[str]) -> str:
        if any(start <= match.start() < end for start, end in protected):
            return match.group(0)
        old, attribute, name = match.group(1), match.group(2) or "", match.group(3)
        moved = NAME_MOVES.get(old, {}).get(name or "")
        return f"prru_pin.{moved}{attribute}" if moved else f"prru_pin.{aliases[old]}{attribute}"

    return pattern.sub(dotted, text)


def iter_files(paths: list[Path], root: Path = ROOT) -> Iterator[Path]:
    """The text files under the given paths, the kept ones (:data:`KEEP`) left out."""
    for path in paths:
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        for file in files:
            skip = "__pycache__" in file.parts or file.suffix not in SUFFIXES
            try:
                kept = file.resolve().relative_to(root.resolve()).as_posix() in KEEP
            except ValueError:
                kept = False
            if not skip and not kept:
                yield file


def _prose_lines(text: str) -> set[int]:
    """Numbers (1-based) of the lines that hold only prose: comment lines, and the lines of a
    multi-line string (a docstring; its first line too when the string starts the line)."""
    out: set[int] = set()
    try:
        for tok in tokenize.generate_tokens(io.StringIO(text).readline):
            if tok.type == tokenize.COMMENT and not tok.line[: tok.start[1]].strip():
                out.add(tok.start[0])
            elif tok.type == tokenize.STRING and tok.end[0] > tok.start[0]:
                alone = not tok.line[: tok.start[1]].strip()  # a docstring, not an argument
                out.update(range(tok.start[0] + (not alone), tok.end[0] + 1))
    except (tokenize.TokenError, SyntaxError):
        return set()
    return out


_PREFIX = re.compile(r"^(\s*)(#: |# |)")
_ARGUMENT = re.compile(r"^\*{0,2}[a-z_][a-z0-9_]*( \([^)]*\))?: ")
# a bullet, a directive, the closing quotes, a section header, an argument (``name: ...``)
_NOT_PROSE = re.compile(r'^(- |\* |\.\. |"""|\w+:$|\*{0,2}[a-z_][a-z0-9_]*( \([^)]*\))?: |$)')


def rewrap(text: str, linenos: set[int]) -> str:
    """Text with the paragraph from each too long prose line on refilled to :data:`LINE`.

    The paragraph is the line and the lines after it with the same indentation and comment
    marker, up to a blank line, a bullet, a directive, a section header (``Args:``) or the
    closing quotes; only its words move. Code lines are left alone.
    """
    prose = _prose_lines(text)
    lines = text.splitlines(keepends=True)
    for k in sorted((n for n in linenos if n in prose), reverse=True):
        first = lines[k - 1].rstrip("\n")
        if len(first) <= LINE:
            continue
        prefix = _PREFIX.match(first).group(0)
        # an argument's entry (``name: text``) continues 4 columns deeper (Google style)
        more = prefix + "    " if _ARGUMENT.match(first[len(prefix) :]) else prefix
        end = k
        while end < len(lines) and end + 1 in prose:
            nxt = lines[end].rstrip("\n")
            body = nxt[len(more) :]
            if not nxt.startswith(more) or body[:1].isspace() or _NOT_PROSE.match(body.strip()):
                break
            end += 1
        words = [first[len(prefix) :]]
        words += [lines[n - 1].rstrip("\n")[len(more) :] for n in range(k + 1, end + 1)]
        filled, current, width = [], "", LINE - len(prefix)
        for word in " ".join(words).split():
            if current and len(current) + 1 + len(word) > width:
                filled.append(current)
                current, width = word, LINE - len(more)
            else:
                current = f"{current} {word}" if current else word
        filled.append(current)
        filled = [prefix + filled[0], *(more + line for line in filled[1:])]
        lines[k - 1 : end] = [f"{line}\n" for line in filled]
    return "".join(lines)


def _new_long_lines(file: Path, old: str, new: str) -> list[tuple[Path, int, int]]:
    """(file, line number, length) of the Python lines over :data:`LINE` that were not before.

    A rewritten prose line (a docstring, a comment) can get too long; the script does not
    rewrap prose, it says where.
    """
    if file.suffix != ".py":
        return []
    before = set(old.splitlines())
    return [
        (file, k, len(line))
        for k, line in enumerate(new.splitlines(), 1)
        if len(line) > LINE and line not in before
    ]


def _sort_imports(files: list[Path]) -> None:
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    python = [str(f) for f in files if f.suffix == ".py"]
    if ruff and python:
        subprocess.run([ruff, "check", "--quiet", "--select", "I", "--fix", *python], check=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "paths", nargs="*", type=Path, help="files or folders (default: %(default)s)"
    )
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if stale")
    parser.add_argument("--no-ruff", action="store_true", help="do not sort the imports")
    parser.add_argument("--root", type=Path, default=ROOT, help="the repository (default: here)")
    args = parser.parse_args(argv)
    root = args.root.resolve()
    aliases = read_aliases(root / "prru_pin" / "_aliases.py")
    paths = args.paths or [root / p for p in DEFAULT_PATHS if (root / p).exists()]
    changed: list[Path] = []
    long_lines: list[tuple[Path, int, int]] = []
    for file in iter_files(paths, root):
        text = file.read_text(encoding="utf-8")
        new = rewrite_text(text, file, aliases, root)
        if file.suffix == ".py" and new != text:
            before = set(text.splitlines())
            changed_lines = {k for k, line in enumerate(new.splitlines(), 1) if line not in before}
            new = rewrap(new, changed_lines)
        if new != text:
            changed.append(file)
            long_lines += _new_long_lines(file, text, new)
            if not args.check:
                file.write_text(new, encoding="utf-8")
    for file in changed:
        print(("stale: " if args.check else "rewritten: ") + str(file))
    for file, lineno, length in long_lines:
        print(f"{file}:{lineno}: now {length} characters (> {LINE}): rewrap it", file=sys.stderr)
    if changed and not args.check and not args.no_ruff:
        _sort_imports(changed)
    return 1 if args.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
