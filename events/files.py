"""Event-camera files in and out, as tonic-style event arrays.

``read_events(path)`` returns a structured array of ``snn_graph.EVENT_DTYPE``
(x, y int16; t int64 µs as recorded; p int8, 1 = ON, 0 = OFF), sorted by
time, from:

========  ===========================================  ====================
format    files                                        decoded by
========  ===========================================  ====================
npy       ``.npy``: structured, or (N, 4) x, y, t, p   numpy
npz       ``.npz``: key ``events`` + extra arrays      numpy
h5        ``.h5``/``.hdf5`` in the DSEC layout         h5py (+ hdf5plugin)
evt2      Prophesee RAW EVT 2.0 (``.raw``)             ``events.formats.prophesee``
evt21     Prophesee RAW EVT 2.1 (``.raw``)             ``events.formats.prophesee``
evt3      Prophesee RAW EVT 3.0 (``.raw``)             ``events.formats.prophesee``
dat       Prophesee DAT CD events (``.dat``)           ``events.formats.prophesee``
aedat4    iniVation AEDAT 4 (``.aedat4``)              ``aedat`` package
========  ===========================================  ====================

The format is the declared one (``format=``), else the file's magic bytes or
RAW header, else its suffix. A file that does not decode as its format, is
empty, truncated, or unknown raises ``InputError`` saying what, where and how
to fix it; errors of reader libraries never escape as tracebacks.

``write_events`` writes npy, npz and DSEC-layout HDF5. ``describe`` reports
format, sensor size, event count and duration (for a CLI). ``fit_to_input``
crops a region of a real sensor and rescales it to the network's 128 x 128
input; ``spinning_dot_input`` applies it to the Prophesee spinning-dot
recording (the real analogue of the paper's circular-trajectory test).

This module imports no backend: it only makes and checks event arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snn_graph import limits
from snn_graph.atomic import atomic_path
from snn_graph.errors import InputError, Location, suggest
from snn_graph.program import EVENT_DTYPE, check_events, make_events

from .formats import prophesee

FORMATS = ("npy", "npz", "h5", "evt2", "evt21", "evt3", "dat", "aedat4")
_ALIASES = {"raw": "raw", "hdf5": "h5", "dsec": "h5", "evt2.0": "evt2", "evt2.1": "evt21", "evt3.0": "evt3",
            "aedat": "aedat4"}
_SUFFIX = {".npy": "npy", ".npz": "npz", ".h5": "h5", ".hdf5": "h5", ".hdf": "h5", ".raw": "raw",
           ".dat": "dat", ".aedat4": "aedat4"}
_MAGIC = ((b"\x93NUMPY", "npy"), (b"PK\x03\x04", "npz"), (b"\x89HDF\r\n\x1a\n", "h5"), (b"#!AER-DAT4", "aedat4"))


def _err(what: str, path, fix: str) -> InputError:
    return InputError(what, Location(str(path)), fix=fix)


@dataclass
class EventFile:
    """What a file holds: ``describe(path)`` returns one.

    ``sensor_size`` is (width, height) in pixels and ``size_source`` says
    whether the file stated it or it was inferred from the largest
    coordinates; times are µs as recorded; ``duration_ms`` = last - first.
    """

    path: str
    format: str
    sensor_size: tuple[int, int] | None
    size_source: str
    n_events: int
    t_first_us: int | None
    t_last_us: int | None
    n_on: int = 0
    header: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def duration_ms(self) -> float:
        if self.t_first_us is None:
            return 0.0
        return (self.t_last_us - self.t_first_us) / 1000.0

    def __str__(self) -> str:
        size = f"{self.sensor_size[0]}x{self.sensor_size[1]} ({self.size_source})" if self.sensor_size else "unknown"
        lines = [f"{self.path}: {self.format}", f"  sensor      {size}",
                 f"  events      {self.n_events:,} ({self.n_on:,} ON, {self.n_events - self.n_on:,} OFF)",
                 f"  duration    {self.duration_ms:.3f} ms"]
        if self.t_first_us is not None:
            lines.append(f"  time        {self.t_first_us} .. {self.t_last_us} µs")
        lines += [f"  note        {n}" for n in self.notes]
        return "\n".join(lines)


# --------------------------------------------------------------------------- format choice

def _normalise_format(fmt: str, path) -> str:
    f = str(fmt).lower().lstrip(".").replace(" ", "")
    f = _ALIASES.get(f, f)
    if f not in FORMATS and f != "raw":
        raise _err(f"unknown event-file format {fmt!r}", path, suggest(fmt, FORMATS))
    return f


def detect_format(path, head: bytes | None = None) -> str:
    """The format a file's magic bytes, RAW header or suffix say ('raw' = a
    Prophesee RAW whose EVT version the header decides)."""
    path = Path(path)
    if head is None:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    for magic, fmt in _MAGIC:
        if head.startswith(magic):
            return fmt
    if head.startswith(b"#!AER-DAT"):
        raise _err("this is an AEDAT 2/3 file (jAER / cAER); only AEDAT 4 is read", path,
                   "convert it to AEDAT 4 with DV (dv-processing's convert tool), or export it to .npy")
    if head.startswith(b"%"):
        text = head.decode("latin-1").lower()
        if "% evt " in text or "% format " in text:
            return "raw"
        if path.suffix.lower() in (".raw", ".dat"):
            return _SUFFIX[path.suffix.lower()]
        return "dat"  # DAT headers have no evt/format line
    fmt = _SUFFIX.get(path.suffix.lower())
    if fmt is None:
        raise _err(f"cannot tell the format of this file (suffix {path.suffix or 'none'!r}, no known magic bytes)",
                   path, f"pass format= one of {', '.join(FORMATS)}, or give the file its usual suffix "
                   f"({', '.join(sorted(_SUFFIX))})")
    return fmt


# --------------------------------------------------------------------------- readers

def _open_bytes(path) -> bytes:
    path = Path(path)
    if not path.exists():
        raise _err("no such event file", path, "check the path (relative paths start from the working directory)")
    if path.is_dir():
        raise _err("this is a folder, not an event file", path, "give the path of a file inside it")
    n_bytes, most = path.stat().st_size, limits.limit("events") * _MAX_BYTES_PER_EVENT + _CONTAINER_BYTES
    if n_bytes > most:
        raise _err(f"the file is {n_bytes:,} bytes, more than an event file within the limit of "
                   f"{limits.limit('events'):,} events can be ({most:,} bytes)", path, limits.how_to_raise("events"))
    data = path.read_bytes()
    if not data:
        raise _err("the event file is empty (0 bytes)", path,
                   "the recording or copy failed; record or copy it again")
    return data


def _read_raw(path, data: bytes, declared: str | None, allow_truncated: bool):
    """Decode a RAW file; ``declared`` is evt2, evt21 or evt3, or None / 'raw' to follow the header."""
    try:
        header = prophesee.parse_header(data)
    except prophesee.FormatError as e:
        raise _err(e.what, path, e.fix) from None
    stated = header.encoding
    if declared in ("evt2", "evt21", "evt3"):
        if stated and stated != declared:
            raise _err(f"declared format {declared} but the file's header says {stated}", path,
                       f"pass format={stated!r} (or leave format= out to follow the header)")
        enc = declared
    elif stated in ("evt2", "evt21", "evt3"):
        enc = stated
    elif stated:
        raise _err(f"the RAW header states encoding {stated!r}, which is not read (EVT 2.0, 2.1 and 3.0 are)",
                   path, "convert the recording to EVT 3.0 or EVT 2.0 with Metavision (metavision_file_to_raw)")
    else:
        raise _err("a RAW file without '% evt' or '% format' header line: its encoding is unknown", path,
                   "pass format='evt2', 'evt21' or 'evt3' (the camera's encoding)")
    payload = data[header.n_bytes:]
    if not payload:
        raise _err(f"the file has a {enc.upper()} header but no event data", path,
                   "the file is truncated or the recording was empty; copy or record it again")
    word = {"evt2": 4, "evt21": 8, "evt3": 2}[enc]
    notes = []
    # decode the whole words first: if they do not decode, the encoding is wrong (a header
    # lying about it, or garbage), which matters more than a partial last word
    partial = len(payload) % word
    whole = payload[:len(payload) - partial]
    try:
        if enc == "evt2":
            x, y, t, p = prophesee.decode_evt2(whole, header.n_bytes)
        elif enc == "evt21":
            layout = header.format_options().get("endianness")
            x, y, t, p = prophesee.decode_evt21(whole, header.n_bytes,
                                                layout if layout in ("little", "legacy") else None)
        else:
            x, y, t, p = prophesee.decode_evt3(whole, header.n_bytes)
    except prophesee.FormatError as e:
        raise _err(e.what, path, e.fix) from None
    if partial:
        if not allow_truncated:
            raise _err(f"the {enc.upper()} data is {len(payload)} bytes, not a whole number of {word}-byte words "
                       f"(the last {partial} bytes, from byte {header.n_bytes + len(whole)}, are a partial word)",
                       path, "the file is truncated: copy it again, or pass allow_truncated=True to read the "
                       "whole words")
        notes.append(f"dropped a partial {word}-byte word at the end (truncated file)")
    return enc, header, x, y, t, p, notes


def _read_dat(path, data: bytes, allow_truncated: bool):
    notes = []
    try:
        header = prophesee.parse_header(data)
        payload = data[header.n_bytes:]
        partial = (len(payload) - 2) % 8 if len(payload) > 2 else 0  # after the event type and size bytes
        if partial and allow_truncated:
            payload = payload[:len(payload) - partial]
            notes.append("dropped a partial 8-byte event at the end (truncated file)")
        x, y, t, p = prophesee.decode_dat(payload, header.n_bytes)
    except prophesee.FormatError as e:
        raise _err(e.what, path, e.fix) from None
    return header, x, y, t, p, notes


def _short(e: Exception, limit: int = 160) -> str:
    """A library's message, cut short: a garbled file can put its garbage in it."""
    text = f"{type(e).__name__}: {e}"
    text = "".join(c if c.isascii() and c.isprintable() else "?" for c in text)
    return text if len(text) <= limit else text[:limit] + " ..."


_MAX_BYTES_PER_EVENT = 64  # no format here spends more bytes on one event (a file larger than the limit allows)
_CONTAINER_BYTES = 1 << 20  # and a file's own headers and tables beside them (an HDF5 file of 100 events: 16 kB)


def _check_npy_header(f, n_bytes: int, path, what: str) -> None:
    """Read a .npy header from ``f`` and refuse, before numpy allocates anything, an array larger than
    the events limit or than the ``n_bytes`` that hold it (a garbled header)."""
    from numpy.lib import format as npf

    try:
        version = npf.read_magic(f)
        shape, _order, dtype = (npf.read_array_header_1_0(f) if version == (1, 0) else npf.read_array_header_2_0(f))
    except Exception as e:  # noqa: BLE001 - numpy raises ValueError, SyntaxError, TokenError... on garbage
        raise _err(f"cannot read the {what} header ({_short(e)})", path,
                   "the file is truncated or corrupt; write it again with write_events()") from None
    if dtype.hasobject:
        raise _err(f"the {what} file holds Python objects ({dtype}), which are not read: unpickling them would "
                   "run code from the file", path, "store a structured array (x, y, t, p) of numbers, e.g. with "
                   "write_events()")
    count = int(np.prod(shape, dtype=object)) if shape else 1
    rows = int(shape[0]) if shape else 1
    if limits.over("events", rows):
        raise _err(f"the {what} header declares {rows:,} events, more than the limit of "
                   f"{limits.limit('events'):,}", path, limits.how_to_raise("events"))
    need = count * dtype.itemsize
    if need > n_bytes:
        raise _err(f"the {what} header declares {list(shape)} of {dtype} ({need:,} bytes) but only {n_bytes:,} "
                   "bytes follow", path, "the file is truncated or its header is corrupt; write it again")


def _read_npy(path) -> np.ndarray:
    try:
        with open(path, "rb") as f:
            _check_npy_header(f, Path(path).stat().st_size, path, ".npy")
        a = np.load(path, allow_pickle=False)
    except InputError:
        raise
    except Exception as e:  # EOFError on a cut header, ValueError on a cut body or garbled header...
        raise _err(f"cannot read the .npy file ({_short(e)})", path,
                   "the file is truncated or not a numpy array; write it again with write_events()") from None
    if a.dtype.names is None:
        if a.ndim == 2 and a.shape[1] == 4 and np.issubdtype(a.dtype, np.number):
            return make_events(a[:, 0], a[:, 1], a[:, 2], a[:, 3])
        raise _err(f"the .npy file holds an array of shape {a.shape} and dtype {a.dtype}", path,
                   "store a structured array (x, y, t, p) or an (N, 4) table of x, y, t (µs), p")
    return check_events(a, str(path))


def read_event_arrays(path) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` event file (``events`` plus extras such as
    ground truth) or of a DSEC HDF5 file (``events`` plus ``t_offset``,
    ``ms_to_idx``); ``events`` is checked and sorted."""
    path = Path(path)
    _open_bytes(path)
    fmt = detect_format(path)
    if fmt == "h5":
        return _read_h5(path, everything=True)
    if fmt != "npz":
        return {"events": read_events(path)}
    try:
        with np.load(path, allow_pickle=False) as z:
            for info in z.zip.infolist():  # every member's header, before numpy allocates its array
                with z.zip.open(info) as f:
                    _check_npy_header(f, info.file_size, path, f".npz member {info.filename!r}")
            arrays = {k: z[k] for k in z.files}
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - zipfile, zlib, numpy's header parser: all mean a corrupt file
        raise _err(f"cannot read the .npz file ({_short(e)})", path,
                   "the file is truncated or corrupt; write it again with write_events()") from None
    if "events" not in arrays:
        raise _err(f"the .npz file has no 'events' array (it has {', '.join(sorted(arrays)) or 'nothing'})", path,
                   "store the events under the key 'events': write_events(path, events, **extra)")
    ev = arrays["events"]
    if ev.dtype.names is None and ev.ndim == 2 and ev.shape[1] == 4:
        ev = make_events(ev[:, 0], ev[:, 1], ev[:, 2], ev[:, 3])
    arrays["events"] = _as_events(check_events(ev, str(path)), path)
    return arrays


def _read_h5(path, everything: bool = False):
    try:
        import h5py
    except ImportError:
        raise _err("reading HDF5 event files needs the h5py package", path, "pip install 'snn-compile[events]'") from None
    try:
        import hdf5plugin  # noqa: F401  (DSEC files are Blosc-compressed; the plugin registers the filter)
    except ImportError:
        pass
    try:
        with h5py.File(path, "r") as f:
            if "events" not in f or not all(k in f["events"] for k in "xytp"):
                keys = ", ".join(f.keys()) or "nothing"
                raise _err(f"HDF5 file without the DSEC layout events/x, events/y, events/t, events/p "
                           f"(top level has {keys})", path,
                           "write it with write_events(path.h5, events), or convert it to that layout")
            g = f["events"]
            lens = {k: g[k].shape[0] for k in "xytp"}
            if len(set(lens.values())) != 1:
                raise _err(f"events/x, y, t, p have different lengths {lens}", path,
                           "the file is corrupt or was written partly; write it again")
            if limits.over("events", lens["t"]):  # from the datasets' shapes, before a compressed one is read
                raise _err(f"the HDF5 file declares {lens['t']:,} events, more than the limit of "
                           f"{limits.limit('events'):,}", path, limits.how_to_raise("events"))
            missing = _missing_filters(g)
            if missing:  # h5py's own error names neither the filter nor the fix
                raise _err(f"events/x, y, t, p are compressed with {', '.join(missing)}, which h5py cannot "
                           "decode here", path, "pip install hdf5plugin (DSEC files use Blosc), then read it again")
            t_offset = int(f["t_offset"][()]) if "t_offset" in f else 0
            x, y, t, p = (g[k][:] for k in "xytp")
            extra = {k: f[k][()] for k in f.keys() if k != "events" and isinstance(f[k], h5py.Dataset)} \
                if everything else {}
            if "ms_to_idx" in f and not everything:
                _check_ms_to_idx(f["ms_to_idx"][:], t, path)
    except InputError:
        raise
    except OSError as e:
        raise _err(f"cannot read the HDF5 file ({_short(e)})", path,
                   "the file is truncated or not HDF5; copy or write it again") from None
    except Exception as e:
        raise _err(f"cannot read the HDF5 file ({_short(e)})", path,
                   "the file is corrupt; copy or write it again") from None
    ev = make_events(x, y, t.astype(np.int64) + t_offset, (p > 0).astype(np.int8))
    if everything:
        return {"events": ev, **extra}
    return ev


def _missing_filters(group) -> list[str]:
    """The compression filters of ``group``'s x, y, t, p that this h5py cannot decode, as 'name (filter N)'."""
    from h5py import h5z

    missing = set()
    for k in "xytp":
        plist = group[k].id.get_create_plist()
        for i in range(plist.get_nfilters()):
            code, _flags, _values, name = plist.get_filter(i)
            if not h5z.filter_avail(code):
                missing.add(f"{name.decode('latin-1') or 'a filter'} (filter {code})")
    return sorted(missing)


def _check_ms_to_idx(ms_to_idx, t_rel, path):
    """DSEC's index: ms_to_idx[ms] is the first event with t >= ms * 1000 (relative to t_offset)."""
    if len(ms_to_idx) and len(t_rel):
        expect = np.searchsorted(t_rel, np.arange(len(ms_to_idx)) * 1000, side="left")
        if not np.array_equal(expect, ms_to_idx):
            raise _err("ms_to_idx does not index the events' times (it should hold, for each ms, the index of "
                       "the first event at or after it)", path,
                       "the file's events or index were changed apart; write it again with write_events()")


def _read_aedat4(path):
    try:
        import aedat
    except ImportError:
        raise _err("reading AEDAT 4 files needs the aedat package", path, "pip install 'snn-compile[events]'") from None
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
        packets = [pk["events"] for pk in decoder if "events" in pk]
    except Exception as e:  # the Rust reader raises RuntimeError with a short reason
        raise _err(f"cannot decode the AEDAT 4 file ({_short(e)})", path,
                   "the file is truncated or corrupt; copy it again, or re-export it from DV") from None
    ev_streams = {k: s for k, s in streams.items() if s.get("type") == "events"}
    if not ev_streams:
        raise _err("the AEDAT 4 file has no event stream (only " +
                   (", ".join(s.get("type", "?") for s in streams.values()) or "nothing") + ")", path,
                   "record with the event output enabled")
    size = next(((s["width"], s["height"]) for s in ev_streams.values() if "width" in s), None)
    if packets:
        a = np.concatenate(packets)
        pol = a["on"] if "on" in a.dtype.names else a["p"]
        ev = make_events(a["x"], a["y"], a["t"].astype(np.int64), pol.astype(np.int8))
    else:
        ev = np.zeros(0, EVENT_DTYPE)
    return ev, size


def _as_events(ev: np.ndarray, path) -> np.ndarray:
    """Our dtype, polarity 1/0 (some tools write -1 for OFF), sorted by time."""
    ev = check_events(ev, str(path))  # the fields' types first: a file may hold anything
    if ev.dtype != EVENT_DTYPE or (len(ev) and np.any(np.diff(ev["t"]) < 0)):
        ev = make_events(ev["x"], ev["y"], ev["t"], ev["p"])
    if len(ev) and not np.isin(ev["p"], (0, 1)).all():
        vals = np.unique(ev["p"])
        if set(vals.tolist()) <= {-1, 0, 1}:
            ev["p"] = (ev["p"] > 0).astype(np.int8)
        else:
            raise _err(f"polarity values {vals[:8].tolist()} are not ON/OFF", path,
                       "store p as 1 (ON) / 0 (OFF), or -1 for OFF")
    if len(ev) and ((ev["x"] < 0).any() or (ev["y"] < 0).any()):
        raise _err("negative pixel coordinates", path, "the x and y columns hold pixel indices from 0; check them")
    return ev


def _load(path, format=None, allow_truncated=False, sensor_size=None):
    """(events, EventFile) of any supported file."""
    path = Path(path)
    data = _open_bytes(path)
    declared = _normalise_format(format, path) if format else None
    try:
        found = detect_format(path, data[:4096])
    except InputError:
        if not declared:
            raise
        found = None  # no magic, header or suffix: trust the declared format, the decoder checks it
    raw_family = ("raw", "evt2", "evt21", "evt3")
    if declared and found and declared != found and not (declared in raw_family and found == "raw"):
        by = "suffix" if found == _SUFFIX.get(path.suffix.lower()) else "contents"
        raise _err(f"declared format {declared} but the file looks like {found} (by its {by})", path,
                   f"pass format={found!r} or leave format= out")
    fmt = declared or found
    header: dict[str, str] = {}
    notes: list[str] = []
    size, size_source = None, "unknown"
    if fmt in ("raw", "evt2", "evt21", "evt3"):
        enc, hdr, x, y, t, p, notes = _read_raw(path, data, declared, allow_truncated)
        fmt, header = enc, hdr.fields
        size, size_source = hdr.sensor_size()
        ev = _raw_events(path, x, y, t, p, sensor_size or size, notes)
    elif fmt == "dat":
        hdr, x, y, t, p, notes = _read_dat(path, data, allow_truncated)
        header = hdr.fields
        size, size_source = hdr.sensor_size()
        ev = _raw_events(path, x, y, t, p, sensor_size or size, notes)
    elif fmt == "npy":
        ev = _as_events(_read_npy(path), path)
    elif fmt == "npz":
        ev = read_event_arrays(path)["events"]
    elif fmt == "h5":
        ev = _as_events(_read_h5(path), path)
    else:
        ev, size = _read_aedat4(path)
        size_source = "AEDAT 4 stream info" if size else "unknown"
        ev = _as_events(ev, path)
    if sensor_size:
        size, size_source = tuple(sensor_size), "given"
    if size is None and len(ev):
        size, size_source = (int(ev["x"].max()) + 1, int(ev["y"].max()) + 1), "inferred from the largest x, y"
    info = EventFile(str(path), fmt, size, size_source, len(ev),
                     int(ev["t"][0]) if len(ev) else None, int(ev["t"][-1]) if len(ev) else None,
                     int((ev["p"] == 1).sum()), header, notes)
    return ev, info


def _raw_events(path, x, y, t, p, size, notes) -> np.ndarray:
    """Sensor-bounds check (a decoding that lands outside the sensor is a wrong
    format or corrupt data), then sort: EVT 3.0 may carry a few µs of disorder."""
    if size is not None and len(x):
        out = (x >= size[0]) | (y >= size[1])
        n_out = int(out.sum())
        if n_out > max(10, len(x) // 1000):
            k = int(np.argmax(out))
            raise _err(f"{n_out} of {len(x)} decoded events lie outside the {size[0]}x{size[1]} sensor "
                       f"(first: x={int(x[k])}, y={int(y[k])})", path,
                       "the file is corrupt, or its header states the wrong encoding or geometry: pass the right "
                       "format= or sensor_size=(width, height)")
        if n_out:  # a handful of glitch words: Prophesee's own decoders drop them too
            keep = ~out
            x, y, t, p = x[keep], y[keep], t[keep], p[keep]
            notes.append(f"dropped {n_out} events outside the sensor")
    if len(t) > 1:
        back = np.diff(t) < 0
        if back.any():
            notes.append(f"{int(back.sum())} events out of time order by up to {int(-np.diff(t).min())} µs; sorted")
    return make_events(x, y, t, p)


def read_events(path, format: str | None = None, *, allow_truncated: bool = False,
                sensor_size: tuple[int, int] | None = None) -> np.ndarray:
    """Events of an event-camera file as an ``EVENT_DTYPE`` array sorted by t (µs as recorded).

    ``format``: one of ``FORMATS`` (or 'raw' to let the RAW header choose the
    EVT version); None decides from magic bytes, header and suffix.
    ``allow_truncated``: drop a partial last word of a RAW or DAT file instead of
    refusing it. ``sensor_size`` (width, height) overrides the header's for
    the bounds check of RAW/DAT decoding.
    """
    return _load(path, format, allow_truncated, sensor_size)[0]


def read_events_and_info(path, format: str | None = None) -> tuple[np.ndarray, EventFile]:
    """``read_events`` and ``describe`` from one decoding of the file."""
    return _load(path, format, False)


def describe(path, format: str | None = None, *, allow_truncated: bool = False) -> EventFile:
    """Format, sensor size, event count, ON count and duration of a file."""
    return _load(path, format, allow_truncated)[1]


# --------------------------------------------------------------------------- writers

def write_events(path, events: np.ndarray, **extra) -> Path:
    """Write events to ``.npy`` (structured), ``.npz`` (``events`` + ``extra``
    arrays, compressed) or ``.h5``/``.hdf5`` (DSEC layout: ``events/x, y, t, p``
    with t in µs relative to ``t_offset``, plus ``ms_to_idx``; ``extra`` arrays
    become top-level datasets; events of the same µs keep their order). Returns the path."""
    path = Path(path)
    events = check_events(events, f"events for {path}")
    fmt = _SUFFIX.get(path.suffix.lower())
    if fmt not in ("npy", "npz", "h5"):
        raise _err(f"cannot write events as {path.suffix or 'a file without suffix'!r}", path,
                   "use a .npy, .npz or .h5 suffix")
    ev = events.astype(EVENT_DTYPE) if events.dtype != EVENT_DTYPE else events
    if fmt == "npy":
        if extra:
            raise _err(f"a .npy file holds one array; extra arrays {', '.join(extra)} would be lost", path,
                       "write to .npz (or .h5) to keep them")
        with atomic_path(path) as tmp:
            np.save(tmp, ev, allow_pickle=False)
    elif fmt == "npz":
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, events=ev, **{k: np.asarray(v) for k, v in extra.items()})
    else:
        ev = ev[np.argsort(ev["t"], kind="stable")]
        t_offset = int(ev["t"][0]) if len(ev) else 0
        rel = ev["t"] - t_offset
        if len(rel) and rel[-1] >= 2 ** 32:  # refused before anything is written, naming the user's path
            raise _err(f"the events span {rel[-1] / 1e6:.0f} s, more than DSEC's uint32 µs times hold (71 min)",
                       path, "split the recording into parts shorter than 71 minutes")
        for k in extra:
            if k in ("t_offset", "ms_to_idx"):  # (an extra named 'events' is refused by Python itself)
                raise _err(f"{k!r} is part of the DSEC layout", path, "name the extra array differently")
        with atomic_path(path) as tmp:
            _write_h5(tmp, ev, rel.astype(np.uint32), t_offset, extra)
    return path


def _write_h5(path, ev, rel, t_offset, extra):
    """``ev`` sorted by time, ``rel`` its times from ``t_offset``, as DSEC's uint32 µs."""
    import h5py

    n_ms = int(rel[-1]) // 1000 + 1 if len(rel) else 0
    ms_to_idx = np.searchsorted(rel, np.arange(n_ms, dtype=np.int64) * 1000, side="left").astype(np.uint64)
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        kw = dict(compression="gzip") if len(ev) else {}  # (level 4, h5py's default)
        g.create_dataset("x", data=ev["x"].astype(np.uint16), **kw)
        g.create_dataset("y", data=ev["y"].astype(np.uint16), **kw)
        g.create_dataset("t", data=rel, **kw)
        g.create_dataset("p", data=ev["p"].astype(np.uint8), **kw)
        f.create_dataset("t_offset", data=np.int64(t_offset))
        f.create_dataset("ms_to_idx", data=ms_to_idx, **kw)
        for k, v in extra.items():
            f.create_dataset(k, data=np.asarray(v))


# --------------------------------------------------------------------------- to the network's input

def fit_to_input(events: np.ndarray, sensor_size: tuple[int, int], roi: tuple[int, int, int, int] | None = None,
                 out_size: int = 128, time_scale: float = 1.0, t0_us: int | None = None) -> np.ndarray:
    """Events of a sensor region, rescaled to an ``out_size`` x ``out_size`` input.

    ``roi`` = (x0, y0, w, h) in sensor pixels (default: the whole sensor); it
    must lie on the sensor. Coordinates map as ``floor((x - x0) * out_size / w)``
    (a 256-px window becomes 128 px by halving). Times become
    ``round((t - t0) * time_scale)`` µs from ``t0_us`` (default: the first
    event kept), so ``time_scale`` > 1 slows motion down: speeds in output
    px/s are ``sensor speed * (out_size / w) / time_scale``.
    """
    events = check_events(events, "events to fit")
    sw, sh = int(sensor_size[0]), int(sensor_size[1])
    x0, y0, w, h = roi if roi is not None else (0, 0, sw, sh)
    if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > sw or y0 + h > sh:
        raise InputError(f"region of interest (x0={x0}, y0={y0}, w={w}, h={h}) does not lie on the "
                         f"{sw}x{sh} sensor", fix=f"choose 0 <= x0, x0 + w <= {sw}, 0 <= y0, y0 + h <= {sh}")
    if time_scale <= 0:
        raise InputError(f"time_scale must be positive, got {time_scale}", fix="use e.g. 10 to slow motion tenfold")
    fields = [events.dtype[f] for f in ("x", "y", "t", "p")]
    if _fit_pass is not None and all(f.kind in "iu" for f in fields):
        # one compiled pass (the live loop crops every chunk); its output is in the input's order
        first = -1
        if t0_us is None:  # the first event kept
            inside = _first_inside(events["x"], events["y"], x0, y0, w, h)
            first = int(events["t"][inside]) if inside >= 0 else 0
        out = np.empty(len(events), EVENT_DTYPE)
        n, in_order = _fit_pass(events["x"], events["y"], events["t"], events["p"], x0, y0, w, h, int(out_size),
                                int(t0_us) if t0_us is not None else first, float(time_scale),
                                out["x"], out["y"], out["t"], out["p"])
        out = out[:n]
        return out if in_order else out[np.argsort(out["t"], kind="stable")]
    x = events["x"].astype(np.int64)
    y = events["y"].astype(np.int64)
    keep = (x >= x0) & (x < x0 + w) & (y >= y0) & (y < y0 + h)
    ev = events[keep]
    xs = ((ev["x"].astype(np.int64) - x0) * out_size) // w
    ys = ((ev["y"].astype(np.int64) - y0) * out_size) // h
    if t0_us is None:
        t0_us = int(ev["t"][0]) if len(ev) else 0
    t = np.rint((ev["t"].astype(np.int64) - int(t0_us)) * float(time_scale)).astype(np.int64)
    keep_t = t >= 0
    return make_events(xs[keep_t], ys[keep_t], t[keep_t], ev["p"][keep_t])


def _first_inside_py(x, y, x0, y0, w, h):
    """The index of the first event inside the region, -1 if none."""
    for k in range(x.shape[0]):
        if x0 <= x[k] < x0 + w and y0 <= y[k] < y0 + h:
            return k
    return -1


def _fit_pass_py(x, y, t, p, x0, y0, w, h, out_size, t0, scale, ox, oy, ot, op):
    """fit_to_input's numpy operations per event, in one pass, for integer fields: the events inside the
    region, their coordinates scaled (floor), their times round((t - t0) * scale) (half to even, in
    float64) and those at or after 0 kept, written to ``ox .. op``. Returns how many, and whether their
    times are in order (else the caller sorts them, as make_events would)."""
    n = 0
    in_order = True
    last = np.int64(0)
    for k in range(t.shape[0]):
        xk = np.int64(x[k])
        yk = np.int64(y[k])
        if xk < x0 or xk >= x0 + w or yk < y0 or yk >= y0 + h:
            continue
        tk = np.int64(np.rint(np.float64(np.int64(t[k]) - t0) * scale))
        if tk < 0:
            continue
        if n and tk < last:
            in_order = False
        last = tk
        ox[n] = ((xk - x0) * out_size) // w
        oy[n] = ((yk - y0) * out_size) // h
        ot[n] = tk
        op[n] = p[k]
        n += 1
    return n, in_order


try:
    from numba import njit

    _fit_pass = njit(cache=True, nogil=True)(_fit_pass_py)
    _first_inside = njit(cache=True, nogil=True)(_first_inside_py)
except ImportError:  # the numpy path serves every input
    _fit_pass = _first_inside = None


@dataclass
class Trajectory:
    """A blob's path estimated from events: centre of the fitted circle (px),
    radius (px), angular speed (rad/s, + = counter-clockwise in image
    coordinates with y down) and the RMS distance of the path from the circle."""

    centre: tuple[float, float]
    radius: float
    omega_rad_s: float
    fit_rms_px: float
    times_us: np.ndarray
    path_xy: np.ndarray

    @property
    def speed_px_s(self) -> float:
        return abs(self.omega_rad_s) * self.radius

    @property
    def rev_per_s(self) -> float:
        return abs(self.omega_rad_s) / (2 * np.pi)


def blob_trajectory(events: np.ndarray, bin_us: int = 500, min_events: int = 20) -> Trajectory:
    """Where the (single) moving blob is, per time bin, and the circle through it.

    The blob's position in a bin is the median x, y of its events (robust to
    the sensor's background noise); the circle is the least-squares (Kåsa) fit
    x² + y² + D x + E y + F = 0 to those positions; the angular speed is the
    slope of the unwrapped angle around the centre against time.
    """
    events = check_events(events, "events")
    if len(events) < min_events:
        raise InputError(f"only {len(events)} events: too few to find a moving blob",
                         fix="give a recording (or window) with a moving object in it")
    t = events["t"].astype(np.int64)
    b = (t - t[0]) // bin_us
    order = np.argsort(b, kind="stable")
    b_sorted = b[order]
    edges = np.flatnonzero(np.diff(b_sorted)) + 1
    groups = np.split(order, edges)
    pts, ts = [], []
    for g in groups:
        if len(g) >= min_events:
            pts.append((np.median(events["x"][g]), np.median(events["y"][g])))
            ts.append(float(np.median(t[g])))
    pts = np.asarray(pts, dtype=np.float64)
    ts = np.asarray(ts)
    if len(pts) < 5:
        raise InputError(f"only {len(pts)} time bins of {bin_us} µs hold {min_events}+ events: cannot fit a path",
                         fix="use a longer recording or a larger bin_us")
    A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    rhs = -(pts ** 2).sum(axis=1)
    (D, E, F), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cx, cy = -D / 2, -E / 2
    r = float(np.sqrt(max(cx * cx + cy * cy - F, 0.0)))
    dist = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    # angle with y pointing up (image rows grow downwards), so + is counter-clockwise on screen
    ang = np.unwrap(np.arctan2(-(pts[:, 1] - cy), pts[:, 0] - cx))
    omega = float(np.polyfit(ts / 1e6, ang, 1)[0])
    return Trajectory((float(cx), float(cy)), r, omega, float(np.sqrt(np.mean((dist - r) ** 2))), ts, pts)


@dataclass
class FittedInput:
    """Events ready for the network's input and how they were made."""

    events: np.ndarray
    roi: tuple[int, int, int, int]
    time_scale: float
    duration_ms: float
    sensor: Trajectory
    speed_px_s: float  # of the blob in the output, px/s

    def __str__(self) -> str:
        s = self.sensor
        return (f"{len(self.events):,} events over {self.duration_ms:.1f} ms; ROI {self.roi}; circle centre "
                f"({s.centre[0]:.1f}, {s.centre[1]:.1f}) r {s.radius:.1f} px, {s.rev_per_s:.1f} rev/s, "
                f"{s.speed_px_s:,.0f} px/s on the sensor -> {self.speed_px_s:.0f} px/s after x{self.time_scale:.2f} "
                f"time stretch")


def spinning_dot_input(path, out_size: int = 128, speed_px_s: float = 500.0, window: int = 256,
                       format: str | None = None) -> FittedInput:
    """The Prophesee spinning-dot recording as the network's input.

    Recipe (shared/data/README.md): crop a ``window`` x ``window`` region
    centred on the circle the dot describes, scale it to ``out_size`` (256 ->
    128 halves coordinates) and stretch time so the dot moves at
    ``speed_px_s`` in output pixels (the network's range is 0-1000 px/s; the
    dot does ~13,000 px/s on the sensor). The circle's centre, radius and
    angular speed come from the events (``blob_trajectory``), not constants;
    the window must hold the circle plus the dot (radius + ~13 px).
    """
    if not 0 < speed_px_s <= 1000:
        raise InputError(f"speed_px_s={speed_px_s} is outside the network's 0-1000 px/s range",
                         fix="choose a target speed in (0, 1000] px/s")
    ev, info = _load(path, format)
    traj = blob_trajectory(ev)
    sw, sh = info.sensor_size
    half = window // 2
    if traj.radius + 15 > half:
        raise InputError(f"the circle (radius {traj.radius:.0f} px) does not fit a {window}-px window",
                         Location(str(path)), fix=f"use window >= {int(2 * (traj.radius + 15)) + 1}")
    x0 = int(np.clip(round(traj.centre[0]) - half, 0, sw - window))
    y0 = int(np.clip(round(traj.centre[1]) - half, 0, sh - window))
    scale = out_size / window
    time_scale = traj.speed_px_s * scale / speed_px_s
    out = fit_to_input(ev, (sw, sh), (x0, y0, window, window), out_size, time_scale)
    duration_ms = float(int(out["t"][-1]) // 1000 + 1) if len(out) else 0.0  # whole ms, past the last event
    return FittedInput(out, (x0, y0, window, window), float(time_scale), duration_ms, traj,
                       traj.speed_px_s * scale / time_scale)


__all__ = ["EventFile", "FORMATS", "FittedInput", "Trajectory", "blob_trajectory", "describe", "detect_format",
           "fit_to_input", "read_event_arrays", "read_events", "spinning_dot_input", "write_events"]

