"""Prophesee event files: RAW (EVT 2.0, EVT 2.1, EVT 3.0) and DAT.

Vectorised numpy decoders that follow Prophesee's published format
descriptions (docs.prophesee.ai, "EVT 2.0/2.1/3.0 Format") and OpenEB's
reference decoders (``hal/cpp/include/metavision/hal/decoders``).

Why our own decoders and not ``expelliarmus``: expelliarmus 1.1.12 decodes
EVT 2.0 and DAT correctly (the tests use it as an independent oracle), but it
has no EVT 2.1, reports corrupt input only as text on stderr, and gets EVT 3.0
time wrong (see ``decode_evt3``). The decoders here raise ``FormatError``
with the byte offset of the first bad word; ``events.files`` turns that
into an ``InputError`` naming the file and the fix.

All decoders return ``(x, y, t, p)`` as int64 arrays in file order, ``t`` in
microseconds as the sensor counted them (not shifted to start at 0), ``p`` 1
for ON (brighter), 0 for OFF.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np


class FormatError(ValueError):
    """Bytes that do not decode as the stated format; ``fix`` says what to do."""

    def __init__(self, what: str, fix: str):
        super().__init__(what)
        self.what = what
        self.fix = fix


# Sensor size (width, height) per Prophesee HAL plugin / sensor generation,
# for RAW files whose header has no geometry line (older firmware wrote only
# ``% plugin_name``). Gen3/3.1 are VGA, Gen4/4.1 and IMX636 HD, GenX320 320².
_PLUGIN_GEOMETRY = (
    ("genx320", (320, 320)),
    ("imx636", (1280, 720)),
    ("imx646", (1280, 720)),
    ("gen41", (1280, 720)),
    ("gen4", (1280, 720)),
    ("gen31", (640, 480)),
    ("gen3", (640, 480)),
    ("atis", (304, 240)),
)


@dataclass
class Header:
    """The ``% key value`` lines at the start of a RAW or DAT file."""

    lines: list[str] = field(default_factory=list)
    fields: dict[str, str] = field(default_factory=dict)
    n_bytes: int = 0  # where the binary payload starts

    @property
    def encoding(self) -> str | None:
        """'evt2', 'evt21', 'evt3' as the header states it, else None."""
        fmt = self.fields.get("format")
        if fmt:
            name = fmt.split(";")[0].strip().upper()
            return {"EVT2": "evt2", "EVT21": "evt21", "EVT3": "evt3"}.get(name, name.lower())
        evt = self.fields.get("evt")
        if evt:
            return {"2.0": "evt2", "2.1": "evt21", "3.0": "evt3"}.get(evt.strip(), "evt" + evt.strip())
        return None

    def format_options(self) -> dict[str, str]:
        """``key=value`` options of the ``% format NAME;k=v;...`` line."""
        fmt = self.fields.get("format", "")
        out = {}
        for part in fmt.split(";")[1:]:
            if "=" in part:
                k, v = part.split("=", 1)
                out[k.strip().lower()] = v.strip()
        return out

    def sensor_size(self) -> tuple[tuple[int, int] | None, str]:
        """((width, height), where it came from) or (None, 'unknown')."""
        opt = self.format_options()
        if "width" in opt and "height" in opt:
            return (int(opt["width"]), int(opt["height"])), "header format line"
        geo = self.fields.get("geometry")
        if geo:
            m = re.match(r"\s*(\d+)\s*[xX]\s*(\d+)", geo)
            if m:
                return (int(m.group(1)), int(m.group(2))), "header geometry line"
        lower = {k.lower(): v for k, v in self.fields.items()}
        if "width" in lower and "height" in lower:  # DAT files: "% Width 304", "% Height 240"
            try:
                return (int(lower["width"]), int(lower["height"])), "header width/height lines"
            except ValueError:
                pass
        plugin = self.fields.get("plugin_name", "").lower()
        for key, size in _PLUGIN_GEOMETRY:
            if key in plugin:
                return size, f"sensor of plugin {self.fields['plugin_name']}"
        return None, "unknown"


def parse_header(data: bytes) -> Header:
    """Read the leading ``%`` text lines (each ends with a newline)."""
    h = Header()
    pos = 0
    while pos < len(data) and data[pos:pos + 1] == b"%":
        end = data.find(b"\n", pos)
        if end < 0:
            raise FormatError("the text header never ends (no newline after a '%' line)",
                              "the file is truncated inside its header; copy it again from the source")
        line = data[pos + 1:end].decode("latin-1").strip()
        pos = end + 1
        if line.lower() == "end":  # OpenEB writes "% end" as the last header line
            h.lines.append(line)
            break
        h.lines.append(line)
        key, _, value = line.partition(" ")
        if key:
            h.fields.setdefault(key, value.strip())
    h.n_bytes = pos
    return h


def _ffill(mask: np.ndarray) -> np.ndarray:
    """For each position, the index of the last True at or before it (-1 if none)."""
    idx = np.where(mask, np.arange(len(mask)), -1)
    return np.maximum.accumulate(idx) if len(idx) else idx


def _words(payload: bytes, itemsize: int, encoding: str, offset: int) -> np.ndarray:
    n = len(payload) // itemsize
    if len(payload) % itemsize:
        raise FormatError(
            f"the {encoding.upper()} data is {len(payload)} bytes, not a whole number of "
            f"{itemsize}-byte words (the last {len(payload) % itemsize} bytes after byte "
            f"{offset + n * itemsize} are a partial word)",
            "the file is truncated: copy it again, or pass allow_truncated=True to drop the partial word")
    return np.frombuffer(payload, dtype=f"<u{itemsize}", count=n)


def _check_types(types: np.ndarray, allowed: set[int], encoding: str, offset: int, itemsize: int) -> None:
    bad = ~np.isin(types, list(allowed))
    if bad.any():
        k = int(np.argmax(bad))
        raise FormatError(
            f"word {k} (byte {offset + k * itemsize}) has type 0x{int(types[k]):X}, which {encoding.upper()} "
            f"does not define ({int(bad.sum())} such words of {len(types)})",
            f"the file is corrupt or is not {encoding.upper()}: check the header's '% evt' / '% format' "
            "line, or pass the right format= (evt2, evt21, evt3)")


def _time_high_loops(values: np.ndarray, half_range: int) -> np.ndarray:
    """Count wraps of a TIME_HIGH counter: a drop by at least half its range is a wrap,
    a smaller drop a glitch (OpenEB's rule)."""
    drop = np.zeros(len(values), dtype=np.int64)
    if len(values) > 1:
        drop[1:] = (values[:-1].astype(np.int64) - values[1:].astype(np.int64)) >= half_range
    return np.cumsum(drop)


def decode_evt2(payload: bytes, offset: int = 0):
    """EVT 2.0: 32-bit words, type in bits 31..28.

    CD_OFF (0) / CD_ON (1): ts[27:22] x[21:11] y[10:0]; EVT_TIME_HIGH (8): bits
    27..0 are time bits 33..6. t = TIME_HIGH << 6 | ts, 34 bits (wraps after
    4 h 46 min). Events before the first TIME_HIGH have no time and are dropped.
    """
    w = _words(payload, 4, "evt2", offset)
    typ = (w >> 28).astype(np.int64)
    _check_types(typ, {0x0, 0x1, 0x8, 0xA, 0xE, 0xF}, "evt2", offset, 4)
    is_th = typ == 0x8
    th_vals = (w[is_th] & 0x0FFFFFFF).astype(np.int64)
    loops = _time_high_loops(th_vals, 1 << 27)
    th_rank = np.cumsum(is_th) - 1  # which TIME_HIGH word governs each word
    cd = np.flatnonzero((typ <= 1) & (th_rank >= 0))
    r = th_rank[cd]
    t = (loops[r] << 34) + (th_vals[r] << 6) + ((w[cd] >> 22) & 0x3F).astype(np.int64)
    x = ((w[cd] >> 11) & 0x7FF).astype(np.int64)
    y = (w[cd] & 0x7FF).astype(np.int64)
    return x, y, t, typ[cd]


def decode_evt21(payload: bytes, offset: int = 0, layout: str | None = None):
    """EVT 2.1: 64-bit words, type in bits 63..60.

    EVT_NEG (0) / EVT_POS (1): ts[59:54] x[53:43] y[42:32] valid[31:0], one event
    at x + k for each set bit k of ``valid``; EVT_TIME_HIGH (8): bits 59..32 are
    time bits 33..6. ``layout`` 'little' (whole word little-endian, GenX320 and
    current OpenEB) or 'legacy' (two little-endian 32-bit halves, upper half
    first: IMX636, ``endianness=legacy`` in the header); None tries both and
    keeps the one whose word types are all defined.
    """
    raw = _words(payload, 8, "evt21", offset)
    layouts = [layout] if layout else ["little", "legacy"]
    last_error = None
    for lay in layouts:
        w = raw if lay == "little" else ((raw << np.uint64(32)) | (raw >> np.uint64(32)))
        typ = (w >> np.uint64(60)).astype(np.int64)
        try:
            _check_types(typ, {0x0, 0x1, 0x8, 0xA, 0xE, 0xF}, "evt21", offset, 8)
        except FormatError as e:
            last_error = e
            continue
        break
    else:
        raise last_error
    hi = (w >> np.uint64(32)).astype(np.int64)  # the 32 upper bits: type, ts, x, y / time high
    is_th = typ == 0x8
    th_vals = hi[is_th] & 0x0FFFFFFF
    loops = _time_high_loops(th_vals, 1 << 27)
    th_rank = np.cumsum(is_th) - 1
    cd = np.flatnonzero((typ <= 1) & (th_rank >= 0))
    r = th_rank[cd]
    t_word = (loops[r] << 34) + (th_vals[r] << 6) + ((hi[cd] >> 22) & 0x3F)
    x_word = (hi[cd] >> 11) & 0x7FF
    y_word = hi[cd] & 0x7FF
    valid = (w[cd] & np.uint64(0xFFFFFFFF)).astype("<u4")
    bits = np.unpackbits(valid.view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
    row, k = np.nonzero(bits)  # row-major: per word, bits in increasing x
    return x_word[row] + k, y_word[row], t_word[row], typ[cd][row]


def decode_evt3(payload: bytes, offset: int = 0):
    """EVT 3.0: 16-bit words, type in bits 15..12, decoded as a state machine.

    EVT_ADDR_Y (0): y[10:0]; EVT_ADDR_X (2): one event, pol[11] x[10:0];
    VECT_BASE_X (3): pol[11] x[10:0] for the vectors that follow; VECT_12 (4) /
    VECT_8 (5): 12 / 8 validity bits, one event at base + k per set bit, then
    base += 12 / 8; EVT_TIME_LOW (6) and EVT_TIME_HIGH (8): bits 11..0 and
    23..12 of a 24-bit µs time base; 7, A, E, F carry no CD event; type 1 is the
    ADDR_Y of non-CD (exposure) events, whose ADDR_X words are skipped.

    Time, and why readers disagree on it: the time base is
    ``TIME_HIGH << 12 | TIME_LOW``. TIME_LOW carries no carry of its own: when
    the 12 low bits roll over, the sensor sends a TIME_HIGH one higher, and the
    24-bit counter wraps (every 2^24 µs = 16.8 s) only when TIME_HIGH drops
    back. A reader that instead counts every *decrease* of TIME_LOW as a 4096-µs
    overflow (expelliarmus 1.1.12, ``evt3.c``: ``time_low_ovfs``) adds 4096 µs at
    each real rollover (already carried by TIME_HIGH) and at each of the small
    backward steps real sensors emit: in the EVK3 street sample one TIME_LOW
    word every ~1000 µs jumps ~11 µs ahead and the next one returns, 9 such
    returns plus 2 rollovers = 11 x 4096 µs = 45 ms too many, 53.9 ms instead
    of the 8.8 ms spanned by its TIME_HIGH words (2861..2863). Like OpenEB we
    overwrite the low bits, reset them when TIME_HIGH changes and count a wrap
    only when TIME_HIGH falls by half its range or more; events stay in file
    order (the caller sorts the few µs of disorder).
    """
    w = _words(payload, 2, "evt3", offset)
    n = len(w)
    typ = (w >> 12).astype(np.int64)
    pay = (w & 0x0FFF).astype(np.int64)
    _check_types(typ, {0x0, 0x1, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7, 0x8, 0xA, 0xE, 0xF}, "evt3", offset, 2)
    widx = np.arange(n)

    # time of every word
    is_th = typ == 0x8
    th_pos = np.flatnonzero(is_th)
    th_vals = pay[th_pos]
    loops = _time_high_loops(th_vals, 1 << 11)
    changed = np.ones(len(th_pos), dtype=bool)
    changed[1:] = th_vals[1:] != th_vals[:-1]
    th_rank = np.cumsum(is_th) - 1
    change_mask = np.zeros(n, dtype=bool)
    change_mask[th_pos[changed]] = True
    last_change = _ffill(change_mask)
    last_low = _ffill(typ == 0x6)
    safe_rank = np.maximum(th_rank, 0)
    low = np.where(last_low > last_change, pay[np.maximum(last_low, 0)], 0)
    t_all = (loops[safe_rank] << 24) + (th_vals[safe_rank] << 12) + low if len(th_pos) else np.zeros(n, np.int64)

    # y and whether the row belongs to CD events
    last_y = _ffill((typ == 0x0) | (typ == 0x1))
    y_all = pay[np.maximum(last_y, 0)] & 0x7FF
    cd_row = (last_y >= 0) & (typ[np.maximum(last_y, 0)] == 0x0)
    ok = cd_row & (th_rank >= 0)

    # single events
    s = np.flatnonzero((typ == 0x2) & ok)
    # vector events: base from the last VECT_BASE_X, advanced by the vectors since
    size = np.where(typ == 0x4, 12, np.where(typ == 0x5, 8, 0))
    csum = np.cumsum(size)
    last_base = _ffill(typ == 0x3)
    v = np.flatnonzero(((typ == 0x4) | (typ == 0x5)) & ok & (last_base >= 0))
    base_word = pay[last_base[v]]
    start_x = (base_word & 0x7FF) + (csum[v] - size[v] - csum[last_base[v]])
    mask = np.where(typ[v] == 0x4, pay[v], pay[v] & 0xFF).astype("<u2")
    bits = np.unpackbits(mask.view(np.uint8).reshape(-1, 2), axis=1, bitorder="little")
    row, k = np.nonzero(bits)

    x = np.concatenate([pay[s] & 0x7FF, start_x[row] + k])
    p = np.concatenate([(pay[s] >> 11) & 1, (base_word[row] >> 11) & 1])
    src = np.concatenate([s, v[row]])
    key = np.concatenate([widx[s] * 16, v[row] * 16 + k])
    order = np.argsort(key, kind="stable")
    src = src[order]
    return x[order], y_all[src], t_all[src], p[order]


def decode_dat(payload: bytes, offset: int = 0):
    """Prophesee DAT (CD): after the header, one byte event type and one byte event
    size (8), then per event uint32 t (µs) and uint32 x[13:0] y[27:14] p[31:28]."""
    if len(payload) < 2:
        raise FormatError("the DAT file has a header but no event type/size bytes after it",
                          "the file is truncated or empty: copy it again from the source")
    ev_type, ev_size = payload[0], payload[1]
    if ev_size != 8 or ev_type not in (0x00, 0x0C):
        raise FormatError(f"the DAT data announces event type 0x{ev_type:02X} of {ev_size} bytes; only CD events "
                          "(type 0x00 or 0x0C, 8 bytes) are known",
                          "give a DAT file of CD events (…_td.dat), or the file is not DAT: check its format")
    body = payload[2:]
    rec = _words(body, 8, "dat", offset + 2)
    t = (rec & np.uint64(0xFFFFFFFF)).astype(np.int64)
    d = (rec >> np.uint64(32)).astype(np.int64)
    x, y, p = d & 0x3FFF, (d >> 14) & 0x3FFF, (d >> 28) & 0xF
    if (p > 1).any():
        k = int(np.argmax(p > 1))
        raise FormatError(f"DAT event {k} (byte {offset + 2 + 8 * k}) has polarity {int(p[k])}; CD events have 0 or 1",
                          "the file is corrupt or holds another event type; check its format")
    return x, y, t, p
