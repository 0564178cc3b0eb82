"""``prru_pin.outputs``: the outputs of one run, validated first, then written all or nothing.

Every refusal of the module doc (a: an input, b: twice one path, c: not a regular file, d: exists
without force, e: a missing or read-only folder) has a test, and so has every failure of the
writing: a failed or interrupted temporary write leaves every target as it was and no temporary
file, a failed rename says which outputs were replaced. Device nodes are never touched: the tests
that aim at ``/dev/null`` forbid ``os.replace`` while they run.
"""

from __future__ import annotations

import os
import socket
import stat
import tempfile
from pathlib import Path

import pytest

from prru_pin import InvalidValueError, OutputExistsError, PrruError
from prru_pin.exceptions import OutputPathError
from prru_pin.outputs import (
    check_input_files,
    check_output_folder,
    check_outputs,
    write_outputs,
)

TEXT_A = "first output\nline two\n"
TEXT_B = '{"second": "output"}\n'


def _temps(folder: Path) -> list[str]:
    """Temporary files of write_outputs left in a folder."""
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture()
def no_replace(monkeypatch):
    """Forbid every rename: a test aimed at a device must fail before any write."""

    def forbidden(src, dst):
        raise AssertionError(f"os.replace({src!r}, {dst!r}) must not be reached")

    monkeypatch.setattr(os, "replace", forbidden)


def _fail_on_call(monkeypatch, name: str, n: int, exc: BaseException) -> None:
    """Make ``os.<name>`` raise ``exc`` on its n-th call (1-based); the others run normally."""
    real = getattr(os, name)
    calls = {"n": 0}

    def wrapper(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise exc
        return real(*args, **kwargs)

    monkeypatch.setattr(os, name, wrapper)


# ------------------------------------------------------------------------------------- success
def test_writes_every_output_and_returns_the_resolved_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    written = write_outputs({"a.txt": TEXT_A, Path("b.json"): TEXT_B}, force=False)
    assert written == [tmp_path.resolve() / "a.txt", tmp_path.resolve() / "b.json"]
    assert (tmp_path / "a.txt").read_text() == TEXT_A
    assert (tmp_path / "b.json").read_text() == TEXT_B
    assert _temps(tmp_path) == []


def test_text_is_written_byte_for_byte_as_utf8(tmp_path):
    text = "crlf\r\nlone cr\rmicro \u00b5m\n"
    write_outputs({tmp_path / "t.txt": text}, force=False)
    assert (tmp_path / "t.txt").read_bytes() == text.encode("utf-8")


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        write_outputs({tmp_path / "p.txt": "x"}, force=False)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "p.txt").stat().st_mode) == 0o640


def test_force_replaces_existing_regular_files(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    b.write_text("old b")
    write_outputs({a: TEXT_A, b: TEXT_B}, force=True)
    assert (a.read_text(), b.read_text()) == (TEXT_A, TEXT_B)


def test_a_symlinked_output_writes_its_target_and_keeps_the_link(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    assert write_outputs({link: TEXT_A}, force=True) == [real.resolve()]
    assert link.is_symlink() and real.read_text() == TEXT_A


def test_empty_set_of_outputs_writes_nothing(tmp_path):
    assert write_outputs({}, force=False) == []
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------- (a) inputs
def _refused(outputs, match, *, force=True, inputs=(), exc=OutputPathError):
    with pytest.raises(exc, match=match) as info:
        write_outputs(outputs, force=force, inputs=inputs)
    assert isinstance(info.value, PrruError)
    return info.value


def test_an_input_is_never_replaced_even_with_force(tmp_path):
    data = tmp_path / "meas.csv"
    data.write_text("q1\n1\n")
    err = _refused(
        {data: "x", tmp_path / "r.json": "y"}, r"it is the input .*meas\.csv", inputs=[data]
    )
    assert err.path == str(data) and "never replaced, even with force" in err.reason
    assert data.read_text() == "q1\n1\n"
    assert not (tmp_path / "r.json").exists()


def test_an_input_spelled_differently_is_the_same_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    Path("meas.csv").write_text("data")
    _refused({"sub/../meas.csv": "x"}, r"it is the input \./meas\.csv", inputs=["./meas.csv"])
    assert Path("meas.csv").read_text() == "data"


def test_a_symlink_to_an_input_is_the_input(tmp_path):
    data = tmp_path / "meas.csv"
    data.write_text("data")
    link = tmp_path / "out.csv"
    link.symlink_to(data)
    _refused({link: "x"}, r"cannot write .*out\.csv: it is the input .*meas\.csv", inputs=[data])
    assert data.read_text() == "data" and link.is_symlink()


def test_a_hard_link_to_an_input_is_the_input(tmp_path):
    data = tmp_path / "meas.csv"
    data.write_text("data")
    twin = tmp_path / "twin.csv"
    os.link(data, twin)
    _refused(
        {twin: "x"}, r"it is the same file as the input .*meas\.csv \(a hard link\)", inputs=[data]
    )
    assert data.read_text() == "data" and twin.read_text() == "data"


def test_a_missing_input_still_counts_and_none_inputs_are_skipped(tmp_path):
    planned = tmp_path / "not_yet.csv"
    _refused({planned: "x"}, r"it is the input", inputs=[None, planned])
    assert write_outputs({tmp_path / "ok.txt": "x"}, force=False, inputs=[None]) != []


# ------------------------------------------------------------------------------------- (b) twice
def test_two_outputs_on_one_path_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(
        {"o.urdf": "urdf", "./o.urdf": "json"},
        r"cannot write \./o\.urdf: it is also the output o\.urdf; every output of a run needs",
        force=False,
    )
    assert not Path("o.urdf").exists()
    with pytest.raises(OutputPathError, match=r"it is also the output o\.urdf"):
        check_outputs(["o.urdf", "o.urdf"], force=True)  # a list can hold the same text twice


def test_two_outputs_through_a_symlinked_folder_are_one_path(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real")
    _refused(
        {tmp_path / "real" / "o.txt": "a", tmp_path / "alias" / "o.txt": "b"},
        r"it is also the output",
    )


# ------------------------------------------------------------------------------------- (c) kinds
def test_dev_null_is_refused_even_with_force(no_replace):
    err = _refused({"/dev/null": "x"}, r"cannot write /dev/null: it is a character device")
    assert "never replaced, even with force" in err.reason
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert _temps(Path("/dev")) == []


def test_a_device_node_in_a_normal_folder_is_refused(tmp_path, no_replace):
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot create a device node here ({exc})")
    _refused({node: "x"}, r"it is a character device")
    assert stat.S_ISCHR(node.stat().st_mode)


def test_a_fifo_is_refused_and_never_opened(tmp_path, no_replace):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    _refused({fifo: "x"}, r"it is a FIFO \(named pipe\), which is never replaced")
    assert stat.S_ISFIFO(fifo.stat().st_mode)


def test_a_socket_is_refused(no_replace):
    folder = Path(tempfile.mkdtemp(prefix="prru-sock-"))  # AF_UNIX paths are short
    path = folder / "s"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(path))
        _refused({path: "x"}, r"it is a socket")
    path.unlink()
    folder.rmdir()


@pytest.mark.parametrize("via_link", [False, True], ids=["folder", "symlink-to-folder"])
def test_a_folder_is_refused(tmp_path, via_link):
    folder = tmp_path / "out"
    folder.mkdir()
    target = folder
    if via_link:
        target = tmp_path / "link"
        target.symlink_to(folder)
    _refused({target: "x"}, r"it is a folder, which is never replaced")
    assert folder.is_dir() and list(folder.iterdir()) == []


# ------------------------------------------------------------------------------------- (d) exists
def test_an_existing_file_needs_force_and_nothing_is_written(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    b.write_text("keep")
    err = _refused({a: TEXT_A, b: TEXT_B}, r"b\.txt exists", force=False, exc=OutputExistsError)
    assert err.path == str(b)
    assert b.read_text() == "keep" and not a.exists() and _temps(tmp_path) == []


def test_refusals_other_than_exists_come_first(tmp_path):
    """Advice to pass force is given only when force would help."""
    a = tmp_path / "a.txt"
    a.write_text("x")
    _refused({a: "1", tmp_path / "missing" / "b": "2"}, r"does not exist", force=False)


# ------------------------------------------------------------------------------------- (e) folder
def test_a_missing_folder_is_refused(tmp_path):
    _refused(
        {tmp_path / "a.txt": "x", tmp_path / "no" / "b.txt": "y"},
        r"the folder .*no does not exist \(outputs go into an existing folder\)",
        force=False,
    )
    assert not (tmp_path / "a.txt").exists()


def test_a_file_as_folder_is_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    _refused({tmp_path / "file" / "o.txt": "x"}, r"file is not a folder")


def test_a_read_only_folder_is_refused(tmp_path, monkeypatch):
    # os.access, not chmod: the tests may run as root, for whom every folder is writable
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if Path(p) == tmp_path.resolve() else real(p, mode)
    )
    _refused({tmp_path / "o.txt": "x"}, r"the folder .* is not writable")


# ------------------------------------------------------------------------------- all or nothing
@pytest.mark.parametrize("existing", [False, True], ids=["new-targets", "old-targets"])
def test_a_failed_second_temp_write_leaves_everything_as_it_was(tmp_path, monkeypatch, existing):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    if existing:
        a.write_text("old a")
        b.write_text("old b")
    _fail_on_call(monkeypatch, "fsync", 2, OSError(28, "No space left on device"))
    err = _refused({a: TEXT_A, b: TEXT_B}, r"b\.txt: writing failed \(No space left on device\)")
    assert err.path == str(b)
    if existing:
        assert (a.read_text(), b.read_text()) == ("old a", "old b")
    else:
        assert not a.exists() and not b.exists()
    assert _temps(tmp_path) == []
    monkeypatch.undo()
    write_outputs({a: TEXT_A, b: TEXT_B}, force=existing)  # the rerun is not blocked
    assert (a.read_text(), b.read_text()) == (TEXT_A, TEXT_B)


def test_ctrl_c_during_the_temp_writes_leaves_no_temp_file(tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    _fail_on_call(monkeypatch, "fsync", 2, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        write_outputs({a: TEXT_A, b: TEXT_B}, force=False)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    write_outputs({a: TEXT_A, b: TEXT_B}, force=False)
    assert b.read_text() == TEXT_B


def test_a_target_that_changes_before_the_renames_is_refused(tmp_path, monkeypatch):
    """The kinds are checked again after the temp writes: a target turned folder is refused."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    real = os.fsync

    def fsync_then_swap(fd):
        real(fd)
        if a.is_file():
            a.unlink()
            a.mkdir()

    monkeypatch.setattr(os, "fsync", fsync_then_swap)
    _refused({a: TEXT_A, b: TEXT_B}, r"a\.txt: it is a folder")
    assert a.is_dir() and not b.exists() and _temps(tmp_path) == []


def test_a_target_created_meanwhile_is_not_overwritten_without_force(tmp_path, monkeypatch):
    a = tmp_path / "a.txt"
    real = os.fsync

    def fsync_then_create(fd):
        real(fd)
        a.write_text("someone else's")

    monkeypatch.setattr(os, "fsync", fsync_then_create)
    _refused({a: TEXT_A}, r"a\.txt exists", force=False, exc=OutputExistsError)
    assert a.read_text() == "someone else's" and _temps(tmp_path) == []


def test_a_failed_rename_names_the_outputs_already_replaced(tmp_path, monkeypatch):
    a, b, c = (tmp_path / n for n in ("a.txt", "b.txt", "c.txt"))
    _fail_on_call(monkeypatch, "replace", 2, OSError(5, "Input/output error"))
    err = _refused(
        {a: "1", b: "2", c: "3"},
        r"b\.txt: renaming its temporary file onto it failed \(Input/output error\); "
        r"outputs already replaced: .*a\.txt$",
    )
    assert err.path == str(b)
    assert a.read_text() == "1" and not b.exists() and not c.exists()
    assert _temps(tmp_path) == []


def test_stale_temp_files_of_a_killed_run_do_not_block_a_rerun(tmp_path):
    """A run killed before its renames leaves only temp files; the targets are untouched."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    stale = [tmp_path / ".a.txt.0123456789ab.tmp", tmp_path / ".b.txt.ba9876543210.tmp"]
    for s in stale:
        s.write_text("half")
    write_outputs({a: TEXT_A, b: TEXT_B}, force=False)  # no --force needed: nothing was written
    assert (a.read_text(), b.read_text()) == (TEXT_A, TEXT_B)
    assert all(s.read_text() == "half" for s in stale)  # not ours to delete


# ------------------------------------------------------------------------------------- bad calls
def test_bytes_are_written_as_given(tmp_path):
    """A plot's PNG bytes go through the same all-or-nothing writer as the texts."""
    data = bytes(range(256))
    (written,) = write_outputs({tmp_path / "plot.png": data}, force=False)
    assert written.read_bytes() == data


def test_bad_arguments(tmp_path):
    with pytest.raises(InvalidValueError, match=r"text of output .*a\.txt.*a str or bytes"):
        write_outputs({tmp_path / "a.txt": 3.5}, force=False)
    with pytest.raises(InvalidValueError, match=r"output path = 3 is invalid"):
        write_outputs({3: "x"}, force=False)
    with pytest.raises(InvalidValueError, match=r"a non-empty text path"):
        write_outputs({"": "x"}, force=False)
    with pytest.raises(OutputPathError, match=r"not valid UTF-8"):
        write_outputs({tmp_path / "s.txt": "lone surrogate \udcff"}, force=False)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------- helpers
def test_check_outputs_validates_without_writing(tmp_path):
    assert check_outputs([tmp_path / "a"], force=False) == [tmp_path.resolve() / "a"]
    assert list(tmp_path.iterdir()) == []


def test_check_output_folder(tmp_path):
    assert check_output_folder(tmp_path / "new") == tmp_path.resolve() / "new"
    assert check_output_folder(tmp_path) == tmp_path.resolve()
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputPathError, match=r"it is a file, and the files go into a folder"):
        check_output_folder(tmp_path / "f")
    with pytest.raises(OutputPathError, match=r"it is a character device"):
        check_output_folder("/dev/null")


def _read_only(monkeypatch, folder: Path) -> None:
    # os.access, not chmod: the tests may run as root, for whom every folder is writable
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if Path(p) == folder.resolve() else real(p, mode)
    )


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda t: t / "f" / "a" / "b", r"the folder cannot be created: \S+/f is a file, not a"),
        (lambda t: t / "ro" / "new", r"the folder cannot be created: the folder \S+/ro is not"),
        (lambda t: t / ("n" * 256) / "x", r"it cannot be examined \(File name too long\)"),
    ],
    ids=["file-in-the-path", "read-only-parent", "name-too-long"],
)
def test_check_output_folder_that_cannot_be_created(tmp_path, monkeypatch, make, match):
    (tmp_path / "ro").mkdir()
    (tmp_path / "f").write_text("x")
    _read_only(monkeypatch, tmp_path / "ro")
    with pytest.raises(OutputPathError, match=match):
        check_output_folder(make(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "ro"]  # nothing created


# the longest name of tmp_path's file system, whose temporary name (18 bytes more) fits
LONGEST = 255 - 18


@pytest.mark.parametrize(
    ("length", "refused"), [(LONGEST, False), (LONGEST + 1, True)], ids=["fits", "one-too-many"]
)
def test_a_name_whose_temporary_name_is_too_long_is_refused(tmp_path, length, refused):
    assert os.pathconf(tmp_path, "PC_NAME_MAX") == 255  # the file system the lengths assume
    target = tmp_path / ("c" * length)
    if not refused:
        write_outputs({target: TEXT_A}, force=False)
        assert target.read_text() == TEXT_A
        return
    with pytest.raises(OutputPathError, match=rf"temporary name .* is {length + 18} bytes"):
        check_outputs([target], force=False)
    with pytest.raises(OutputPathError, match=rf"use a name of at most {LONGEST} bytes"):
        check_output_folder(tmp_path / "new", [target.name])
    assert list(tmp_path.iterdir()) == []


def test_check_input_files(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "ok.csv").write_text("x")
    check_input_files({"a": tmp_path / "ok.csv", "b": None, "c": tmp_path / "missing"})
    with pytest.raises(
        InvalidValueError, match=r"--urdf = .*pipe.* a regular file to read \(it is a FIFO"
    ):
        check_input_files({"--urdf": tmp_path / "pipe"})
    with pytest.raises(InvalidValueError, match=r"it is a folder"):
        check_input_files({"--params": tmp_path})
