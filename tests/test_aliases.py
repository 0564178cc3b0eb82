"""Tests of :mod:`prru_pin._aliases`: the old import paths of the moved modules keep working, as
the same module objects, without a warning; and of ``scripts/_rewrite_imports.py``, which rewrites
them to the new paths."""

from __future__ import annotations

import importlib
import importlib.util
import pickle
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

import prru_pin
from prru_pin._aliases import ALIASES, AliasFinder, install

ROOT = Path(__file__).resolve().parents[1]
OLD = sorted(ALIASES)

sys.path.insert(0, str(ROOT / "scripts"))
import _rewrite_imports as rewrite  # noqa: E402  (a script, not a package module)


def _ours(caught: list[warnings.WarningMessage]) -> list[str]:
    """The warnings issued from prru_pin's own files (not numpy's or Pinocchio's on import)."""
    return [str(w.message) for w in caught if "prru_pin" in Path(w.filename).parts]


@pytest.mark.parametrize("old", OLD, ids=str)
def test_old_name_is_the_new_module(old):
    sys.modules.pop(f"prru_pin.{old}", None)  # imported afresh through the finder
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(f"prru_pin.{old}")
    assert not _ours(caught)  # the old paths are kept, not deprecated: no warning
    new = importlib.import_module(f"prru_pin.{ALIASES[old]}")
    assert module is new
    assert sys.modules[f"prru_pin.{old}"] is new
    assert getattr(prru_pin, old) is new  # the attribute of the package, as for a real submodule
    assert new.__name__ == f"prru_pin.{ALIASES[old]}"  # its own name and spec, not the alias's
    assert new.__spec__.name == new.__name__


@pytest.mark.parametrize(
    ("statement", "name", "module"),
    [
        ("from prru_pin.io import read_measurements", "read_measurements", "formats.measurements"),
        ("from prru_pin.io import urdf_string", "urdf_string", "formats.urdf"),
        ("from prru_pin.sdf import sdf_to_urdf", "sdf_to_urdf", "formats.sdf"),
        ("from prru_pin.export import model_record", "model_record", "formats._export_record"),
        ("from prru_pin.stillness import stillness", "stillness", "formats.stillness"),
        ("from prru_pin import mjcf_export as m", "m", "formats.mjcf_export"),
    ],
    ids=["io", "io-urdf", "sdf", "export", "stillness", "from-package"],
)
def test_from_imports(statement, name, module):
    namespace: dict[str, object] = {}
    exec(statement, namespace)  # the statement as a user's file has it
    value = namespace[name]
    where = value if isinstance(value, type(prru_pin)) else sys.modules[value.__module__]
    assert where is importlib.import_module(f"prru_pin.{module}")


def test_monkeypatch_through_either_path(monkeypatch):
    import prru_pin.export as old  # isort: skip (the old path: not in the source tree)
    import prru_pin.formats.export as new

    monkeypatch.setattr(old, "write_outputs", "patched")
    assert new.write_outputs == "patched"


def test_find_spec_reload_and_pickle():
    spec = importlib.util.find_spec("prru_pin.mjcf_export")
    assert spec is not None
    import prru_pin.io

    assert importlib.reload(prru_pin.io) is prru_pin.formats.measurements
    from prru_pin.io import read_measurements

    assert pickle.loads(pickle.dumps(read_measurements)) is read_measurements
    assert importlib.util.find_spec("prru_pin.no_such_module") is None  # other names: not ours


def test_install_is_idempotent_and_first():
    finder = install()
    assert install() is finder
    assert sum(isinstance(f, AliasFinder) for f in sys.meta_path) == 1
    assert sys.meta_path[0] is finder


def test_finder_answers_only_its_names():
    finder = AliasFinder({"old": "formats.sdf"})
    assert finder.find_spec("prru_pin.old") is not None
    assert finder.find_spec("prru_pin.sdf") is None
    assert finder.find_spec("prru_pin.old.inner") is None


@pytest.mark.parametrize("old", ["sdf", "io", "export"], ids=str)
def test_fresh_interpreter(old):
    code = textwrap.dedent(
        f"""\
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import prru_pin.{old} as m
        print(m.__name__, [str(w.message) for w in caught if "prru_pin" in w.filename])
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"prru_pin.{ALIASES[old]} []"


# ----------------------------------------------------------------------------------------------
# scripts/_rewrite_imports.py


def test_the_script_reads_the_table():
    assert rewrite.read_aliases() == ALIASES


@pytest.mark.parametrize(
    ("path", "source", "expected"),
    [
        (
            "prru_pin/cli.py",
            "from .io import ORIENTATIONS, urdf_string\n",
            "from .formats.measurements import ORIENTATIONS\n"
            "from .formats.urdf import urdf_string\n",
        ),
        (
            "prru_pin/calibration/report.py",
            "def f():\n    from ..export import model_record  # lazy\n",
            "def f():\n    from ..formats.export import model_record  # lazy\n",
        ),
        (
            "prru_pin/calibration/__init__.py",
            "from ..sdf import sdf_to_urdf as s\n",
            "from ..formats.sdf import sdf_to_urdf as s\n",
        ),
        (
            "tests/test_x.py",
            "from prru_pin import export, loading\nfrom prru_pin import io\n",
            "from prru_pin import loading\nfrom prru_pin.formats import export\n"
            "from prru_pin.formats import measurements as io\n",
        ),
        (
            "tests/test_x.py",
            'import prru_pin.sdf\n"""See :func:`prru_pin.io.urdf_string`."""\n'
            'x = "prru_pin.sdf"  # prru_pin.mjcf_export\n',
            'import prru_pin.formats.sdf\n"""See :func:`prru_pin.formats.urdf.urdf_string`."""\n'
            'x = "prru_pin.sdf"  # prru_pin.formats.mjcf_export\n',
        ),
        ("docs/guide.md", "`prru_pin.bags.import_bag`\n", "`prru_pin.formats.bags.import_bag`\n"),
        (
            "prru_pin/formats/export.py",
            "from .sdf import x\nfrom ..model import y\n",
            "from .sdf import x\nfrom ..model import y\n",
        ),
    ],
    ids=["relative-split", "lazy-two-dots", "package-init", "from-package", "dotted", "md", "new"],
)
def test_rewrite_text(path, source, expected):
    assert rewrite.rewrite_text(source, ROOT / path, ALIASES, ROOT) == expected


def test_rewrap_long_prose():
    entry = (
        "        a: the thing to match, see :func:`prru_pin.reduction.close_matches` and all its"
    )
    source = (
        f'def f(a):\n    """Summary.\n\n    Args:\n{entry} friends.\n        b: next.\n    """\n'
    )
    new = rewrite.rewrite_text(source, ROOT / "prru_pin/x.py", ALIASES, ROOT)
    assert max(map(len, new.splitlines())) > rewrite.LINE  # the rewrite made the entry too long
    changed = {k for k, line in enumerate(new.splitlines(), 1) if line not in source.splitlines()}
    lines = rewrite.rewrap(new, changed).splitlines()
    assert max(map(len, lines)) <= rewrite.LINE
    assert lines[4] == entry.replace("reduction", "formats.reduction")
    assert lines[5] == "            friends."  # an argument continues 4 columns deeper
    assert lines[6] == "        b: next."


def test_rewrite_a_copy_of_the_tree(tmp_path):
    """The script on a copy of the package and scripts: --check then passes, every file still
    compiles, no old dotted path is left outside string literals; the aliases module keeps its."""
    tree = tmp_path / "repo"
    for folder in ("prru_pin", "scripts"):
        shutil.copytree(ROOT / folder, tree / folder, ignore=shutil.ignore_patterns("__pycache__"))
    # the tree itself imports the new paths (it was rewritten): a module of old ones to rewrite
    (tree / "prru_pin" / "old_paths.py").write_text(
        '"""Uses :func:`prru_pin.io.read_measurements`."""\n\n'
        "from .io import read_measurements\nfrom .sdf import sdf_to_urdf\n"
        "import prru_pin.conventional\n"
    )
    run = [sys.executable, str(tree / "scripts" / "_rewrite_imports.py"), "--root", str(tree)]
    done = subprocess.run([*run, "--no-ruff"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("rewritten: ") == 1 and "old_paths.py" in done.stdout
    again = subprocess.run([*run, "--check"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout
    pattern = rewrite.dotted_pattern(ALIASES)
    for file in rewrite.iter_files([tree / "prru_pin"], tree):
        text = file.read_text(encoding="utf-8")
        compile(text, str(file), "exec")
        strings = rewrite.code_strings(text)
        stale = [
            m.group(0)
            for m in pattern.finditer(text)
            if not any(start <= m.start() < end for start, end in strings)
        ]
        assert not stale, f"{file}: {stale}"
    assert '"io": "formats.measurements"' in (tree / "prru_pin" / "_aliases.py").read_text("utf-8")
