"""Files written whole or not at all.

Every result file the project writes (npz, npy, h5, csv, json, md, yaml, png) goes to a temporary name in
the same folder and is renamed over the target once complete (``os.replace`` is atomic on one file
system). A run killed mid-write leaves the previous file, or none, never half of one that a resumed run
would trust; the temporary file is removed when the writer fails, and ``remove_stale`` removes those of
writers that were killed.

    with atomic_path("out/report.png") as tmp:   # tmp keeps the suffix: savefig, np.savez see .png, .npz
        fig.savefig(tmp)
    write_text("out/report.md", text)
"""

from __future__ import annotations

import os
import re
from contextlib import contextmanager
from pathlib import Path

#: the name ``atomic_path`` gives its temporary file: ``.<stem>.tmp-<pid><suffix>``
_TEMPORARY = re.compile(r"^\..+\.tmp-(\d+)(\.[^.]*)?$")


@contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` (same suffix) that becomes ``path`` when the block succeeds."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")  # _TEMPORARY matches it
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise


@contextmanager
def atomic_open(path, mode: str = "w", **kw):
    """``open`` for writing, atomically (text or binary by ``mode``)."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kw) as f:
            yield f


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def savefig(fig, path, **kw) -> Path:
    """``fig.savefig(path)``, atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kw)
    return Path(path)


def remove_stale(folder) -> list[Path]:
    """Remove, under ``folder``, the temporary files of writers killed mid-write (SIGKILL, a lost machine):
    those whose process no longer runs. Nothing would read them (the target was never replaced), but they
    are litter in a results folder. Returns what was removed."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for f in folder.rglob(".*.tmp-*"):
        m = _TEMPORARY.match(f.name)
        if not m or not f.is_file():
            continue
        try:
            os.kill(int(m.group(1)), 0)
            continue  # its writer still runs
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # another user's live process
        f.unlink(missing_ok=True)
        removed.append(f)
    return removed
