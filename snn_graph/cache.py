"""Where the project keeps what is slow to build, and how cached results are tied to the code that made them.

Two roots, both inside a checkout's own ``.cache`` folder, never in $HOME (an installed copy, which has
no checkout, uses the user's cache folder instead):

- ``build_cache_dir``: compiled code (Brian2's generated C++ and Cython). Moved with
  ``SNN_COMPILE_BUILD_CACHE``.
- ``cache_dir``: results (shared simulations, sPyNNaker reports). ``SNN_COMPILE_CACHE`` moves them (the test
  suite points it at a temporary folder, so tests never write results into the checkout).

A cached result carries ``source_fingerprint()``: a hash of every source file that computes results. A result
whose fingerprint differs was made by other code and is recomputed, never mixed in.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]

#: The packages whose code (and data files) decide a simulation's or an experiment's numbers.
RESULT_PACKAGES = ("snn_graph", "backends", "events", "pinball_model", "sim", "closed_loop", "experiments")
_SUFFIXES = (".py", ".yaml", ".json", ".npz")


def _default_root() -> Path:
    """A checkout's ``.cache``; for an installed copy (no pyproject.toml beside the packages, e.g. in
    site-packages) the user's cache, ``$XDG_CACHE_HOME/snn-compile`` or ``~/.cache/snn-compile``."""
    if (PROJECT / "pyproject.toml").is_file():
        return PROJECT / ".cache"
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    return (Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache") / "snn-compile"


def cache_dir(name: str) -> Path:
    """``<result cache root>/<name>`` (not created)."""
    return Path(os.environ.get("SNN_COMPILE_CACHE") or _default_root()) / name


def build_cache_dir(name: str) -> Path:
    """``<build cache root>/<name>`` (not created): compiled code, kept between runs and test sessions."""
    return Path(os.environ.get("SNN_COMPILE_BUILD_CACHE") or _default_root()) / name


def project_version() -> str:
    """The installed distribution's version, else (a checkout not installed) pyproject.toml's."""
    from importlib.metadata import PackageNotFoundError, version

    pyproject = PROJECT / "pyproject.toml"
    if pyproject.is_file():  # a checkout: its own version, installed or not
        import re

        found = re.search(r'^version = "([^"]+)"', pyproject.read_text(), re.M)
        if found:
            return found.group(1)
    try:
        return version("snn-compile")
    except PackageNotFoundError:
        return "unknown"


def provenance() -> str:
    """``snn-compile VERSION (source fingerprint F)``: what ``--version`` prints and every report and
    deployment carries."""
    return f"snn-compile {project_version()} (source fingerprint {source_fingerprint()})"


_FINGERPRINTS: dict = {}


def source_fingerprint(packages: tuple[str, ...] = RESULT_PACKAGES, root: Path | None = None) -> str:
    """16 hex digits of SHA-256 over the relative path and bytes of every source and data file of ``packages``.

    The files are listed on every call and re-read only when a size or modification time has changed."""
    root = Path(root or PROJECT)
    files = sorted(p for pkg in packages for p in (root / pkg).rglob("*")
                   if p.suffix in _SUFFIXES and p.is_file() and "__pycache__" not in p.parts)
    stamp = tuple((str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in files)
    key = (str(root), packages)
    if key in _FINGERPRINTS and _FINGERPRINTS[key][0] == stamp:
        return _FINGERPRINTS[key][1]
    h = hashlib.sha256()
    for p in files:
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    digest = h.hexdigest()[:16]
    _FINGERPRINTS[key] = (stamp, digest)
    return digest
