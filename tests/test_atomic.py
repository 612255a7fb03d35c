"""Outputs are written all or none, never over a device or a FIFO, through
symlinks to their targets, keeping a replaced file's mode."""

import os
import stat
import threading

import pytest

from qr3d_slice.atomic import atomic_write, check_outputs, write_outputs
from qr3d_slice.errors import QR3DError


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_all_or_none(tmp_path):
    a = tmp_path / "a.json"
    a.write_text("old")
    with pytest.raises(QR3DError, match="missing"):
        write_outputs([(a, "new"), (tmp_path / "missing" / "x.stl", b"solid")])
    assert a.read_text() == "old" and leftovers(tmp_path) == []
    write_outputs([(a, "new"), (tmp_path / "b.stl", b"solid")])
    assert a.read_text() == "new" and (tmp_path / "b.stl").read_bytes() == b"solid"


def test_device_node_is_written_into_not_replaced(tmp_path):
    null = tmp_path / "null"
    try:
        os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))   # /dev/null's numbers
    except PermissionError:
        pytest.skip("mknod needs root")
    atomic_write(null, "G28\n")
    assert stat.S_ISCHR(os.stat(null).st_mode)
    atomic_write("/dev/null", "G28\n")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_fifo_is_written_into(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    atomic_write(fifo, b"G28\n")
    reader.join(5)
    assert got == [b"G28\n"] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_symlink_writes_its_target(tmp_path):
    target = tmp_path / "real.gcode"
    target.write_text("old")
    link = tmp_path / "link.gcode"
    link.symlink_to(target)
    atomic_write(link, "new")
    assert link.is_symlink() and target.read_text() == "new"


def test_replaced_file_keeps_its_mode(tmp_path):
    f = tmp_path / "part.gcode"
    f.write_text("old")
    os.chmod(f, 0o640)
    atomic_write(f, "new")
    assert stat.S_IMODE(os.stat(f).st_mode) == 0o640 and f.read_text() == "new"
    g = tmp_path / "fresh.gcode"
    atomic_write(g, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(g).st_mode) == 0o666 & ~umask


@pytest.mark.parametrize("name,phrase", [
    ("newdir/", "ends in a slash"),
    ("missing/x.gcode", "no folder missing"),
    (".", "is a folder"),
])
def test_check_outputs_refuses_before_any_work(tmp_path, name, phrase, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(QR3DError, match=phrase):
        check_outputs([name])
    assert not (tmp_path / "newdir").exists()


def test_check_outputs_refuses_one_file_for_two_outputs(tmp_path):
    with pytest.raises(QR3DError, match="two outputs"):
        check_outputs([tmp_path / "a.gcode", None, "-", tmp_path / "a.gcode"])
    check_outputs([tmp_path / "a.gcode", "-", None, "-"])


def test_check_outputs_refuses_a_file_the_run_reads(tmp_path):
    """An output that is one of the run's inputs -- by its name, a symlink or a
    hard link -- would replace it: refused, naming what it is."""
    part = tmp_path / "part.json"
    part.write_text("{}")
    (tmp_path / "link.json").symlink_to(part)
    os.link(part, tmp_path / "hard.json")
    inputs = [(part, "the part file"), ("-", "stdin"), (tmp_path / "gone.step", "the STEP file")]
    for name in ("part.json", "link.json", "hard.json"):
        with pytest.raises(QR3DError, match="is the part file, which this run reads"):
            check_outputs([tmp_path / name], inputs)
    check_outputs([tmp_path / "part.gcode", tmp_path / "gone.step", "-"], inputs)
    assert part.read_text() == "{}"
