"""Files written whole or not at all.

Every result file the project writes (npz, npy, h5, csv, json, md, yaml, png) goes to a temporary name in
the same folder and is renamed over the target once complete (``os.replace`` is atomic on one file
system). A run killed mid-write leaves the previous file, or none, never half of one that a resumed run
would trust; the temporary file is removed when the writer fails.

    with atomic_path("out/report.png") as tmp:   # tmp keeps the suffix: savefig, np.savez see .png, .npz
        fig.savefig(tmp)
    write_text("out/report.md", text)
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` (same suffix) that becomes ``path`` when the block succeeds."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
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
