"""Result files are written whole or not at all (snn_graph/atomic.py): a writer that fails, or is killed,
mid-write leaves the previous file as it was and no temporary behind; the target never holds a partial
file while the writer runs."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from snn_graph.atomic import atomic_open, atomic_path, remove_stale, write_text
from snn_graph.program import Recording

ROOT = Path(__file__).resolve().parents[1]


def test_a_writer_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "report.md"
    write_text(target, "old report\n")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_open(target) as f:
            f.write("new report, first half")
            f.flush()
            assert target.read_text() == "old report\n"  # the target is untouched while the writer runs
            raise RuntimeError("disk full")
    assert target.read_text() == "old report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_a_recording_whose_write_fails_leaves_the_old_npz_loadable(tmp_path, monkeypatch):
    target = tmp_path / "spikes.npz"
    old = Recording(1.0, 0, 10, {"a": (np.array([1, 2]), np.array([0, 3]))})
    old.to_npz(target)

    def half_then_fail(file, **arrays):
        with open(file, "wb") as f:
            f.write(b"PK\x03\x04 half an archive")
        raise OSError("no space left on device")

    monkeypatch.setattr(np, "savez_compressed", half_then_fail)
    with pytest.raises(OSError, match="no space left"):
        Recording(1.0, 0, 10, {"a": (np.array([5]), np.array([1]))}).to_npz(target)
    monkeypatch.undo()
    back = Recording.from_npz(target)
    assert back.same_spikes(old) and back.n_steps == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spikes.npz"]


def test_a_writer_killed_midway_leaves_the_old_file(tmp_path):
    """A separate process writes 64 MiB through atomic_open, slowly; SIGKILL mid-write: the target still
    holds the old bytes, and the dead writer's temporary is what remove_stale removes."""
    target = tmp_path / "big.bin"
    target.write_bytes(b"old" * 1000)
    code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
            "from snn_graph.atomic import atomic_open\n"
            f"with atomic_open({str(target)!r}, 'wb') as f:\n"
            "    for k in range(64):\n"
            "        f.write(b'x' * (1 << 20)); f.flush(); print(k, flush=True); time.sleep(0.05)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    for _ in range(5):  # five MiB written, then killed
        proc.stdout.readline()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    assert target.read_bytes() == b"old" * 1000
    left = [p for p in tmp_path.iterdir() if p != target]
    assert len(left) == 1 and left[0].stat().st_size >= 5 << 20  # the dead writer's temporary
    assert remove_stale(tmp_path) == left and sorted(tmp_path.iterdir()) == [target]


def test_the_temporary_keeps_the_suffix_and_becomes_the_target(tmp_path):
    target = tmp_path / "fig.npz"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".npz" and tmp.parent == target.parent and tmp != target
        np.savez(tmp, x=np.arange(3))
        assert not target.exists()
    assert np.array_equal(np.load(target)["x"], np.arange(3)) and not tmp.exists()


def test_a_temporary_of_a_running_writer_is_kept_and_only_the_dead_writers_go(tmp_path):
    """remove_stale asks whether each temporary's writer still runs (signal 0: nothing is sent): this
    process's own temporary stays (and this process is not signalled), a finished process's goes, and a
    file that only looks like a temporary is not touched."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(done.stdout)
    mine = tmp_path / f".table.csv.tmp-{os.getpid()}.csv"
    gone = tmp_path / "sub" / f".table.csv.tmp-{dead}.csv"
    other = tmp_path / ".notes.tmp-x"
    gone.parent.mkdir()
    for f in (mine, gone, other):
        f.write_text("partial")
    assert remove_stale(tmp_path) == [gone]
    assert mine.exists() and other.exists() and not gone.exists()
    assert remove_stale(tmp_path / "no such folder") == []


def test_write_bytes_writes_the_bytes_whole_and_leaves_no_temporary(tmp_path):
    from snn_graph.atomic import write_bytes

    target = tmp_path / "blob.bin"
    target.write_bytes(b"old")
    assert write_bytes(target, b"\x00\x01new") == target
    assert target.read_bytes() == b"\x00\x01new" and [p.name for p in tmp_path.iterdir()] == ["blob.bin"]


def test_savefig_passes_its_options_to_matplotlib(tmp_path):
    """A 2 x 1 inch figure saved at dpi 50 is 100 x 50 pixels, at dpi 80 160 x 80 (the PNG header's size)."""
    import struct

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from snn_graph.atomic import savefig

    fig = plt.figure(figsize=(2, 1))
    for dpi, size in ((50, (100, 50)), (80, (160, 80))):
        path = savefig(fig, tmp_path / f"f{dpi}.png", dpi=dpi)
        assert struct.unpack(">II", path.read_bytes()[16:24]) == size
    plt.close(fig)


def test_remove_stale_goes_on_past_another_users_writer_and_a_file_already_gone(tmp_path, monkeypatch):
    """A temporary whose writer belongs to another user (``os.kill`` refused) is kept and the search goes on
    to the rest (the folders below are searched after the top one); a temporary that another cleaner removed
    meanwhile is no error."""
    import snn_graph.atomic as atomic

    (tmp_path / "sub").mkdir()
    theirs = tmp_path / ".a.tmp-111.npz"
    dead = tmp_path / "sub" / ".b.tmp-222.npz"
    gone = tmp_path / "sub" / ".c.tmp-333.npz"
    for f in (theirs, dead, gone):
        f.write_bytes(b"x")

    def kill(pid, sig):
        assert sig == 0  # a probe, never a signal
        if pid == 111:
            raise PermissionError
        if pid == 333:
            gone.unlink()  # another cleaner took it between the listing and the removal
        raise ProcessLookupError

    monkeypatch.setattr(atomic.os, "kill", kill)
    removed = atomic.remove_stale(tmp_path)
    assert sorted(p.name for p in removed) == [".b.tmp-222.npz", ".c.tmp-333.npz"]
    assert theirs.exists() and not dead.exists() and not gone.exists()
