"""The text ``.fap`` codec: read every variant that players write, write one canonical form.

The profile this module implements (canonical bytes, every accepted variant and the warning or
error each gives) is ``spec/fap-text-format.md``. In short, a file is an optional header
``version name fps nframes``, then per frame a *mask line* (68 flags 0/1) and a *value line*
(frame number, then one number per set flag; FAP 1 takes 4 numbers and FAP 2 takes 6).

Speed: the whole value section is tokenised and parsed at once with numpy (byte classes for the
checks, ``np.fromstring`` for the numbers); each distinct mask line is parsed once, and one
boolean assignment puts every number in its place. The writer builds fixed-width byte rows and
drops their padding in one pass. Only irregular input (decimal values, bad tokens) takes a
per-token path, which is also the one that finds the exact line of an error.
"""
from __future__ import annotations

import re
import warnings

import numpy as np

from .. import spec
from ..errors import DecodeError, EncodeError, FormatWarning
from ..stream import NUM_EXPRESSION_FIELDS, NUM_VISEME_FIELDS, FapSequence
from .._files import OutputWriter, atomic_output, open_source, source_name
from .registry import Format, register_format

#: Header version fapkit writes (spec/fap-text-format.md, "Canonical form").
CANONICAL_VERSION = "2.1"
#: Versions read without a version warning.
KNOWN_VERSIONS = ("2.0", "2.1", "2.2")
#: Frame rate assumed for a file without a header: every header-less file known (SEMAINE's
#: FAP messages) comes from a 25 fps pipeline, as do all Greta files (fap-text-format.md 1.2).
DEFAULT_FPS = 25.0
#: Greta (Java) writes one spare flag after the 68 (fap-text-format.md 1.4).
GRETA_FLAGS = spec.NUM_FAPS + 1
#: Rows encoded per numpy pass; bounds the writer's temporary arrays to a few tens of MB.
_ENCODE_CHUNK = 16384
#: Longest token that np.fromstring cannot saturate (int64 has 18 safe decimal digits).
_MAX_TOKEN_CHARS = 18
_INT32 = np.iinfo(np.int32)

_INT_RE = re.compile(rb"[+-]?[0-9]+")
_DEC_RE = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NUM_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_VERSION_RE = re.compile(r"[0-9]+\.[0-9]+")
_FLAGS = (b"0", b"1")
_ELF_MAGIC = b"\x7fELF"
_FBA_START = b"\x00\x00\x01\xba"
_UTF8_BOM = b"\xef\xbb\xbf"

__all__ = ["decode_fap_text", "encode_fap_text", "read_fap_text", "write_fap_text", "sniff",
           "FapTextWriter",
           "CANONICAL_VERSION", "DEFAULT_FPS"]


# ---------------------------------------------------------------------------------- warnings
class _Deviations:
    """Issues at most one FormatWarning per kind of deviation per file, naming the first line."""

    #: Kinds found by several passes (header, mask lines, value lines): held back and issued
    #: at the end for the earliest line, so the warning really names the first place.
    DEFERRED = ("whitespace",)

    def __init__(self, source: str):
        self.source = source
        self.seen: set = set()
        self.held: dict = {}

    def __call__(self, kind: str, line: int | None, message: str) -> None:
        if kind in self.DEFERRED:
            if kind not in self.held or (line or 0) < (self.held[kind][0] or 0):
                self.held[kind] = (line, message)
            return
        self._emit(kind, line, message)

    def flush(self) -> None:
        for kind, (line, message) in self.held.items():
            self._emit(kind, line, message)
        self.held.clear()

    def _emit(self, kind, line, message):
        if kind in self.seen:
            return
        self.seen.add(kind)
        where = f"{self.source}, line {line}" if line is not None else self.source
        warnings.warn(FormatWarning(f"{where}: {message}"), stacklevel=5)


def _whitespace_message(line: bytes) -> str:
    """What is wrong with the separators of one line (the canonical form: single spaces)."""
    found = []
    if b"\t" in line:
        found.append("tabs")
    if line[:1].isspace():
        found.append("leading blanks")
    if line[-1:].isspace():
        found.append("trailing blanks")
    if b"  " in line.strip():
        found.append("runs of spaces")
    return (f"separators other than single spaces ({', '.join(found) or 'odd blanks'}); the "
            "canonical form separates fields by one space and has no trailing blanks")


def _excerpt(b: bytes, limit: int = 40) -> str:
    text = b.decode("latin-1")
    return repr(text if len(text) <= limit else text[:limit] + "...")


# ---------------------------------------------------------------------------------- decoding
def decode_fap_text(data, source: str = "<bytes>", *, fps: float | None = None) -> FapSequence:
    """Decode a text ``.fap`` file.

    Parameters
    ----------
    data : bytes or str
        The whole file.
    source : str
        Name used in warnings and errors (a file name).
    fps : float, optional
        Frame rate for a file without a header (otherwise 25 is assumed, with a warning).
        Ignored when the file has a header.

    Returns
    -------
    FapSequence
        ``frame_numbers`` int64 (n,) as written in the file; ``mask`` bool (n, 68);
        ``values`` int32 (n, 68) in FAPU (AU for rotations); ``viseme`` (n, 4) and
        ``expression`` (n, 6) from FAP 1 and FAP 2; ``name`` from the header.

    Raises
    ------
    DecodeError
        With ``source`` and ``line``: what was expected and what was found.

    Warns
    -----
    FormatWarning
        Once per kind of deviation from the canonical form (spec/fap-text-format.md).
    """
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    warn = _Deviations(source)
    _refuse_binary(raw, source)
    if raw.startswith(_UTF8_BOM):
        warn("bom", 1, "the file starts with a UTF-8 byte-order mark, which is skipped")
        raw = raw[len(_UTF8_BOM):]
    raw = _normalise_line_ends(raw, warn)
    lines = raw.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()   # the final newline ends the last line; it does not start another
    # Comment lines start with '#' (after optional blanks) and may appear anywhere; blank lines
    # are skipped too (fap-text-format.md 1.3, as the visage encoder and old Greta do).
    keep = [i for i, ln in enumerate(lines) if (s := ln.lstrip()) and s[:1] != b"#"]
    if len(keep) < len(lines):
        comments = [i for i, ln in enumerate(lines) if ln.lstrip()[:1] == b"#"]
        blanks = [i for i, ln in enumerate(lines) if not ln.strip()]
        if comments:
            warn("comment", comments[0] + 1, f"'#' comment lines ({len(comments)}) are skipped; "
                 "Xface and Greta (Java) cannot read files with comments after the first line")
        if blanks:
            warn("blank", blanks[0] + 1, f"blank lines ({len(blanks)}) are skipped")
    if not keep:
        if not raw:
            raise DecodeError("the file is empty: expected a header 'version name fps nframes' and "
                              "then a mask line and a value line per frame", source=source,
                              line=len(lines) or None)
        raise DecodeError("no header and no frames: the file holds nothing but comments or blank "
                          "lines", source=source, line=len(lines) or None)

    first = keep[0]
    header = _parse_header(lines[first], first + 1, source, warn)
    if header is not None:
        _version, name, fps_read, nframes = header
        data_rows = keep[1:]
    else:
        name, fps_read, nframes = "", None, None
        data_rows = keep
        if _is_lone_number(lines[first]) and len(keep) > 1:
            # SEMAINE's message payload puts one number where a header belongs
            # (fap-text-format.md 1.6, example3.fap).
            warn("no-header", first + 1, f"{_excerpt(lines[first].strip())} stands where a header "
                 "'version name fps nframes' belongs; it is ignored and the file is read as "
                 f"header-less at {_fps_note(fps)}")
            data_rows = keep[1:]
        else:
            warn("no-header", first + 1, "no header line 'version name fps nframes': read as "
                 f"header-less at {_fps_note(fps)} (Greta (Java) drops the first frame of such "
                 "files; fapkit does not)")
        fps_read = float(fps) if fps is not None else DEFAULT_FPS
        if not (np.isfinite(fps_read) and fps_read > 0):
            raise DecodeError(f"fps={fps!r} is not a positive frame rate", source=source)

    mask_lines, value_lines, mask_nos, value_nos = _split_records(lines, data_rows, source, warn)
    seq = _decode_records(mask_lines, value_lines, mask_nos, value_nos, fps_read, name, source, warn)
    if nframes is not None and nframes != len(seq):
        warn("nframes", first + 1, f"the header says {nframes} frames but the file holds "
             f"{len(seq)} mask/value line pairs; all {len(seq)} are read")
    warn.flush()
    return seq


def _fps_note(fps) -> str:
    return f"{fps:g} fps (as passed)" if fps is not None else \
        f"{DEFAULT_FPS:g} fps (pass fps= to choose another rate)"


def _refuse_binary(raw: bytes, source: str) -> None:
    if raw.startswith(_ELF_MAGIC):
        raise DecodeError("this is an ELF executable (a Flipper Zero application also ends in "
                          ".fap), not a text FAP stream", source=source, line=1)
    if raw.startswith(_FBA_START):
        raise DecodeError("this is a binary FBA bitstream (starts with the 0x1BA start code), not a "
                          "text .fap file: read it with fapkit.read", source=source, line=1)
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise DecodeError(f"binary data (a NUL byte at byte offset {nul}), not a text FAP stream",
                          source=source, line=raw.count(b"\n", 0, nul) + 1)


def _normalise_line_ends(raw: bytes, warn) -> bytes:
    if b"\r" in raw:
        crlf = raw.find(b"\r\n")
        if crlf >= 0:
            warn("crlf", raw.count(b"\n", 0, crlf) + 1, "CRLF line endings (the canonical form "
                 "uses LF)")
        raw = raw.replace(b"\r\n", b"\n")
        lone = raw.find(b"\r")
        if lone >= 0:
            warn("cr", raw.count(b"\n", 0, lone) + 1, "carriage returns without a line feed are "
                 "read as line ends (the canonical form uses LF)")
            raw = raw.replace(b"\r", b"\n")
    if raw and not raw.endswith(b"\n"):
        warn("final-newline", raw.count(b"\n") + 1, "the last line has no final newline")
    return raw


def _is_lone_number(line: bytes) -> bool:
    parts = line.split()
    return len(parts) == 1 and _INT_RE.fullmatch(parts[0]) is not None


def _looks_like_flags(tokens) -> bool:
    return len(tokens) >= spec.NUM_FAPS and all(t in _FLAGS for t in tokens[:spec.NUM_FAPS])


def _parse_header(line: bytes, lineno: int, source: str, warn):
    """``(version, name, fps, nframes)`` for a header line; None when the line is a mask line or
    a lone number (no header). Raises DecodeError for anything else."""
    tokens = line.split()
    if _looks_like_flags(tokens) or _is_lone_number(line):
        return None
    expected = "a header 'version name fps nframes' or a mask line of 68 flags 0/1"
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        text = line.decode("latin-1")
        warn("encoding", lineno, "the header is not UTF-8; its name is read as Latin-1")
    parts = text.split()
    if len(parts) < 3:
        raise DecodeError(f"expected {expected}, got {_excerpt(line.strip())}",
                          source=source, line=lineno)
    version, fps_text, n_text = parts[0], parts[-2], parts[-1]
    if not _VERSION_RE.fullmatch(version):
        raise DecodeError(f"expected {expected}; the first field {version!r} is not a version "
                          "number such as 2.1", source=source, line=lineno)
    if version in ("3.1", "3.2"):
        raise DecodeError(f"version {version} is a BAP (body animation) file, not a FAP file",
                          source=source, line=lineno)
    if version == "2.0":
        warn("version", lineno, "version 2.0: VREng divides the values of 2.0 files by 20; fapkit "
             "reads them unchanged, as FAPU")
    elif version == "2.2":
        warn("version", lineno, "version 2.2 (the visage encoder asks for it); read as 2.1, "
             "which is what fapkit writes")
    elif version != CANONICAL_VERSION:
        warn("version", lineno, f"unknown version {version!r} (known: {', '.join(KNOWN_VERSIONS)}); "
             "read as 2.1")
    if not _NUM_RE.fullmatch(fps_text):
        raise DecodeError(f"expected the frame rate as a number in the header's last-but-one "
                          f"field, got {fps_text!r}", source=source, line=lineno)
    fps = float(fps_text)
    if not (np.isfinite(fps) and fps > 0):
        raise DecodeError(f"the header's frame rate {fps_text} is not positive", source=source,
                          line=lineno)
    if _format_fps(fps) != fps_text:
        warn("fps-format", lineno, f"frame rate written as {fps_text!r}; the canonical spelling is "
             f"{_format_fps(fps)!r}")
    if not re.fullmatch(r"[0-9]+", n_text):
        raise DecodeError(f"expected the number of frames as a non-negative integer in the "
                          f"header's last field, got {n_text!r}", source=source, line=lineno)
    # The name is everything between the version and the frame rate, spaces included: Greta
    # writes unquoted paths with spaces (fap-text-format.md 1.2).
    name = text.strip().split(None, 1)[1].rsplit(None, 2)[0] if len(parts) > 3 else ""
    if not name:
        warn("name", lineno, "the header has no name field (version fps nframes)")
    elif len(parts) > 4:
        warn("name", lineno, f"the header name {name!r} contains spaces; Xface and old Greta "
             "read the name as one word and cannot read this header")
    if text != " ".join(parts):
        warn("whitespace", lineno, _whitespace_message(line))
    return version, name, fps, int(n_text)


def _split_records(lines, rows, source, warn):
    """Mask lines and value lines (bytes) with their 1-based line numbers.

    The usual layout is a pair of lines per frame; VREng's transport joins them into one line
    (68 flags, frame number, values), which is recognised from the first two data lines.
    """
    if not rows:
        return [], [], [], []
    t0 = lines[rows[0]].split()
    t1 = lines[rows[1]].split() if len(rows) > 1 else None
    if not _looks_like_flags(t0) and len(t0) in (spec.NUM_FAPS, GRETA_FLAGS):
        _parse_mask(lines[rows[0]], rows[0] + 1, source, lambda *a: None)  # names the bad flag
    if not _looks_like_flags(t0):
        raise DecodeError(f"expected a mask line of 68 flags 0/1, got {_excerpt(lines[rows[0]].strip())}",
                          source=source, line=rows[0] + 1)
    one_record = False
    if len(t0) > GRETA_FLAGS or (len(t0) == GRETA_FLAGS and t0[-1] not in _FLAGS):
        one_record = True
    elif len(t0) == GRETA_FLAGS:
        # 69 tokens of 0/1: Greta's 69 flags, or one record with no FAP set and frame number 0/1.
        # The next line decides (a value line with just a frame number, or another record).
        mask0 = np.array([t == b"1" for t in t0[:spec.NUM_FAPS]])
        empty = not mask0.any()
        pair_ok = t1 is not None and len(t1) in _expected_counts(mask0)
        record_ok = empty and (t1 is None or _looks_like_flags(t1) and len(t1) > spec.NUM_FAPS)
        one_record = record_ok and not pair_ok
    if not one_record:
        mask_rows, value_rows = rows[0::2], rows[1::2]
        return ([lines[i] for i in mask_rows], [lines[i] for i in value_rows],
                [i + 1 for i in mask_rows], [i + 1 for i in value_rows])
    warn("one-record", rows[0] + 1, "mask and values on one line per frame (VREng's transport "
         "form); the canonical form puts them on two lines")
    masks, values = [], []
    for i in rows:
        t = lines[i].split()
        if not _looks_like_flags(t) or len(t) == spec.NUM_FAPS:
            raise DecodeError("expected one record per line (68 flags 0/1, the frame number, the "
                              f"values), as on line {rows[0] + 1}; got {_excerpt(lines[i].strip())}",
                              source=source, line=i + 1)
        masks.append(b" ".join(t[:spec.NUM_FAPS]))
        values.append(b" ".join(t[spec.NUM_FAPS:]))
    nos = [i + 1 for i in rows]
    return masks, values, nos, nos


def _expected_counts(mask68: np.ndarray) -> tuple:
    """Token counts of a value line for a mask: (with FAP 1/2 as 4/6 numbers, as 1/1)."""
    n_low = int(mask68[2:].sum())
    has1, has2 = bool(mask68[0]), bool(mask68[1])
    return (1 + n_low + NUM_VISEME_FIELDS * has1 + NUM_EXPRESSION_FIELDS * has2,
            1 + n_low + has1 + has2)


def _parse_mask(line: bytes, lineno: int, source: str, warn) -> np.ndarray:
    tokens = line.split()
    if len(tokens) not in (spec.NUM_FAPS, GRETA_FLAGS):
        raise DecodeError(f"expected a mask line of 68 flags 0/1, got {len(tokens)} fields "
                          f"{_excerpt(line.strip())} (is a value line missing above?)",
                          source=source, line=lineno)
    for k, t in enumerate(tokens):
        if t not in _FLAGS:
            raise DecodeError(f"mask flag {k + 1} is {_excerpt(t)}; expected 0 or 1",
                              source=source, line=lineno)
    if len(tokens) == GRETA_FLAGS:
        if tokens[-1] != b"0":
            raise DecodeError("the mask line has 69 flags and flag 69 is set; there are only 68 "
                              "FAPs (Greta writes a spare 69th flag, always 0)",
                              source=source, line=lineno)
        warn("69-flags", lineno, "69 mask flags (Greta); the spare 69th flag is 0 and is dropped")
    if b" ".join(tokens) != line:
        warn("whitespace", lineno, _whitespace_message(line))
    return np.array([t == b"1" for t in tokens[:spec.NUM_FAPS]], dtype=bool)


#: Length of a mask line of 68 (or Greta's 69) flags separated by single spaces.
_MASK_BYTES = {2 * spec.NUM_FAPS - 1: spec.NUM_FAPS, 2 * GRETA_FLAGS - 1: GRETA_FLAGS}


def _parse_masks(lines, linenos, source, warn) -> np.ndarray:
    """Distinct mask lines (bytes, in order of first appearance) -> bool (k, 68).

    Lines of single-space-separated flags (after stripping outer blanks) are checked and
    parsed as one byte matrix per length; anything else goes line by line through
    ``_parse_mask``, which names the line and the flag that is wrong.
    """
    stripped = [ln.strip() for ln in lines]
    out = np.zeros((len(lines), spec.NUM_FAPS), bool)
    slow = []
    for length, nflags in _MASK_BYTES.items():
        idx = [i for i, ln in enumerate(stripped) if len(ln) == length]
        if not idx:
            continue
        rows = np.frombuffer(b"".join(stripped[i] for i in idx), np.uint8).reshape(len(idx), length)
        flags, seps = rows[:, 0::2], rows[:, 1::2]
        ok = ((seps == ord(" ")).all(axis=1) & ((flags == ord("0")) | (flags == ord("1"))).all(axis=1))
        if nflags == GRETA_FLAGS:
            ok &= flags[:, -1] == ord("0")
        good = np.flatnonzero(ok)
        out[np.asarray(idx)[good]] = flags[good, :spec.NUM_FAPS] == ord("1")
        slow += [idx[j] for j in np.flatnonzero(~ok)]
        if nflags == GRETA_FLAGS and len(good):
            warn("69-flags", linenos[idx[good[0]]], "69 mask flags (Greta); the spare 69th flag "
                 "is 0 and is dropped")
    slow += [i for i in range(len(lines)) if len(stripped[i]) not in _MASK_BYTES]
    # Collect the deviations of both paths, then report the earliest line of each kind.
    found = [("whitespace", linenos[i], _whitespace_message(lines[i]))
             for i in set(range(len(lines))) - set(slow) if stripped[i] != lines[i]]
    for i in sorted(slow):   # raises, or parses and records its deviations
        out[i] = _parse_mask(lines[i], linenos[i], source, lambda *a: found.append(a))
    for kind, line, message in sorted(found, key=lambda f: f[1]):
        warn(kind, line, message)
    return out


def _decode_records(mask_lines, value_lines, mask_nos, value_nos, fps, name, source, warn):
    # Masks: parse each distinct mask line once (most files have one or a few).
    distinct: dict = {}
    if mask_lines and mask_lines.count(mask_lines[0]) == len(mask_lines):
        distinct[mask_lines[0]] = 0      # the common case: one mask for the whole file
        mask_id = np.zeros(len(mask_lines), np.int64)
    else:
        mask_id = np.fromiter((distinct.setdefault(ln, len(distinct)) for ln in mask_lines),
                              dtype=np.int64, count=len(mask_lines))
    # Ids are handed out in order of first appearance, so np.unique's order is the id order.
    first_use = np.unique(mask_id, return_index=True)[1]
    masks = _parse_masks(list(distinct), [mask_nos[i] for i in first_use], source, warn)
    if len(value_lines) < len(mask_lines):
        raise DecodeError("the mask line has no value line after it: the file ends (expected "
                          "'frame_number values...')", source=source, line=mask_nos[-1])

    flat, counts, offsets = _tokenise_values(value_lines, value_nos, source, warn)

    # Which form each value line has, decided by its token count alone (fap-text-format.md 1.5):
    # FAP 1/2 as 4/6 numbers (standard) or as one number each (Greta); they differ whenever the
    # mask sets FAP 1 or 2.
    n1 = masks[:, 0].astype(np.int64)
    n2 = masks[:, 1].astype(np.int64)
    n_low = masks[:, 2:].sum(axis=1)
    std = (1 + n_low + NUM_VISEME_FIELDS * n1 + NUM_EXPRESSION_FIELDS * n2)[mask_id]
    greta = (1 + n_low + n1 + n2)[mask_id]
    form = np.where(counts == std, 0, np.where(counts == greta, 1, -1))
    bad = np.flatnonzero(form < 0)
    if len(bad):
        r = int(bad[0])
        m = masks[mask_id[r]]
        parts = ["the frame number"]
        if m[0]:
            parts.append(f"{NUM_VISEME_FIELDS} for FAP 1")
        if m[1]:
            parts.append(f"{NUM_EXPRESSION_FIELDS} for FAP 2")
        parts.append(f"1 for each of the {int(m[2:].sum())} low-level FAPs set")
        alt = f" (or {greta[r]} with FAP 1/FAP 2 as one number each)" if greta[r] != std[r] else ""
        raise DecodeError(f"the value line has {counts[r]} numbers, but its mask (line "
                          f"{mask_nos[r]}) asks for {std[r]}{alt}: {', '.join(parts)}",
                          source=source, line=value_nos[r])
    g = np.flatnonzero((form == 1) & (std != greta))
    if len(g):
        warn("fap12-one-number", value_nos[int(g[0])], "FAP 1/FAP 2 written as one number each "
             "(Greta), not as 4 and 6: the number is read as viseme_select1/expression_select1 "
             "and the other sub-fields as 0")

    n = len(value_lines)
    frame_numbers = flat[offsets]
    if n and frame_numbers.min() < 0:  # checked before the table: the first token of a line
        r = int(np.argmax(frame_numbers < 0))
        raise DecodeError(f"frame number {frame_numbers[r]} is negative", source=source,
                          line=value_nos[r])
    # Scatter every token to its place in one (n, 77) table: frame number, 4 viseme fields,
    # 6 expression fields, 66 low-level FAPs. A row's tokens fill the places its mask (and its
    # FAP 1/2 form) selects, in order, so one boolean assignment places them all: the same
    # layout as the writer's. The count check above guarantees the numbers of tokens agree.
    m = masks[mask_id]
    v0, e0, l0 = 1, 1 + NUM_VISEME_FIELDS, 1 + NUM_VISEME_FIELDS + NUM_EXPRESSION_FIELDS
    place = np.empty((n, l0 + spec.NUM_LOW_LEVEL), bool)
    place[:, 0] = True
    place[:, v0:e0] = m[:, :1]
    place[:, e0:l0] = m[:, 1:2]
    place[:, l0:] = m[:, 2:]
    one = form == 1
    place[one, v0 + 1:e0] = False          # Greta's single number goes to select1
    place[one, e0 + 1:l0] = False
    table = np.zeros(place.shape, np.int64)
    table[place] = flat
    viseme = table[:, v0:e0]
    expression = table[:, e0:l0]
    values = np.zeros((n, spec.NUM_FAPS), np.int64)
    values[:, 2:] = table[:, l0:]
    for arr, what in ((values, "value"), (viseme, "viseme field"), (expression, "expression field")):
        out = (arr < _INT32.min) | (arr > _INT32.max)
        if out.any():
            r = int(np.flatnonzero(out.any(axis=1))[0])
            raise DecodeError(f"a {what} is outside the 32-bit integer range", source=source,
                              line=value_nos[r])
    _check_frame_numbers(frame_numbers, value_nos, warn)
    return FapSequence(fps, frame_numbers, m, values.astype(np.int32), viseme.astype(np.int32),
                       expression.astype(np.int32), name=name)


def _check_frame_numbers(fn: np.ndarray, nos, warn) -> None:
    if not len(fn):
        return
    steps = np.diff(fn)
    if (steps <= 0).any():
        r = int(np.flatnonzero(steps <= 0)[0]) + 1
        warn("frame-order", nos[r], f"frame number {fn[r]} follows {fn[r - 1]}: frame numbers do "
             "not increase (kept in file order)")
    if fn[0] != 0:
        warn("frame-numbers", nos[0], f"frame numbers start at {fn[0]}, not 0; kept as they are")
    elif (steps != 1).any():
        r = int(np.flatnonzero(steps != 1)[0]) + 1
        warn("frame-numbers", nos[r], f"frame numbers jump from {fn[r - 1]} to {fn[r]}; kept as "
             "they are")


# Byte classes for the vectorised tokeniser: 0 separator (space, tab, LF), 1 digit, 2 sign,
# 3 anything else (a decimal point, a letter: the careful path handles those).
_CLASS = np.full(256, 3, np.uint8)
_CLASS[[ord(" "), ord("\t"), ord("\n")]] = 0
_CLASS[ord("0"):ord("9") + 1] = 1
_CLASS[[ord("+"), ord("-")]] = 2


def _tokenise_values(value_lines, value_nos, source, warn):
    """All numbers of all value lines: (flat int64 (M,), tokens per line (n,), first token (n,)).

    Fast path: byte classes checked with numpy, numbers parsed by np.fromstring in one call;
    the spelling checks work on token boundaries, not bytes. Anything else (decimals, stray
    characters) goes to ``_tokenise_careful``.
    """
    n = len(value_lines)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    # A leading space makes every token start at a separator -> token edge (no special case
    # for byte 0); the final LF ends the last token.
    blob = b" " + b"\n".join(value_lines) + b"\n"
    buf = np.frombuffer(blob, np.uint8)
    cls = _CLASS[buf]
    if np.count_nonzero(cls == 3):
        return _tokenise_careful(value_lines, value_nos, source, warn)
    is_ws = cls == 0
    # Separator -> token is -1, token -> separator +1; the blob starts and ends with a
    # separator, so the edges alternate start, end, start, end ...
    edge = np.diff(is_ws.view(np.int8))
    flips = np.flatnonzero(edge)
    del edge
    starts = flips[0::2] + 1                     # first byte of each token
    ends = flips[1::2]                           # last byte of each token
    # A sign must open a token and be followed by a digit ("5-3", "-", "--1" are not numbers):
    # every sign byte is the first byte of a token, and the byte after it is a digit.
    first = buf[starts]
    lead_sign = (first == ord("-")) | (first == ord("+"))
    if np.count_nonzero(cls == 2) != np.count_nonzero(lead_sign) or \
            (cls[starts[lead_sign] + 1] != 1).any():
        return _tokenise_careful(value_lines, value_nos, source, warn)
    length = ends - starts + 1
    if length.max() > _MAX_TOKEN_CHARS:
        k = int(np.argmax(length > _MAX_TOKEN_CHARS))
        raise DecodeError(f"number {_excerpt(blob[starts[k]:ends[k] + 1])} is too large for a FAP "
                          "value or frame number", source=source,
                          line=value_nos[blob.count(b"\n", 0, starts[k])])
    flat = np.fromstring(blob, dtype=np.int64, sep=" ")
    if len(flat) != len(starts):   # cannot happen after the checks above; be safe, not silent
        return _tokenise_careful(value_lines, value_nos, source, warn)
    line_len = np.fromiter(map(len, value_lines), np.int64, count=n) + 1
    line_begin = np.cumsum(line_len) - line_len + 1       # after the leading space
    offsets = np.searchsorted(starts, line_begin)
    counts = np.diff(np.append(offsets, len(starts)))

    def line_of(pos):
        return blob.count(b"\n", 0, int(pos))

    # Spelling deviations. Canonical: every token is followed by exactly one separator (a space,
    # or the LF that ends its line), lines do not start with a separator, no tabs.
    gap = starts[1:] - ends[:-1] - 1
    odd_gap = np.flatnonzero(gap != 1)
    tab = blob.find(b"\t")
    trailing = ends[-1] != len(buf) - 2          # blanks after the very last number
    if len(odd_gap) or starts[0] != 1 or tab >= 0 or trailing:
        cands = [int(ends[odd_gap[0]]) + 1] if len(odd_gap) else []
        cands += [1] if starts[0] != 1 else []
        cands += [tab] if tab >= 0 else []
        cands += [int(ends[-1]) + 1] if trailing else []
        r = line_of(min(cands))
        warn("whitespace", value_nos[r], _whitespace_message(value_lines[r]))
    second = buf[starts + 1]                     # a token is followed by at least its separator
    odd = (first == ord("+")) | ((first == ord("0")) & (length > 1)) \
        | ((first == ord("-")) & (second == ord("0")))
    if odd.any():
        pos = int(starts[int(np.argmax(odd))])
        warn("number-spelling", value_nos[line_of(pos)], "numbers written with a '+' sign, "
             "leading zeros or as -0 (the canonical form writes plain integers)")
    return flat, counts, offsets


def _tokenise_careful(value_lines, value_nos, source, warn):
    """Per-token parse of value lines with decimals or stray characters; finds the exact error."""
    flat, counts = [], []
    decimal_line = None
    for ln, no in zip(value_lines, value_nos):
        tokens = ln.split()
        counts.append(len(tokens))
        if b" ".join(tokens) != ln:
            warn("whitespace", no, _whitespace_message(ln))
        for k, t in enumerate(tokens):
            if _INT_RE.fullmatch(t):
                flat.append(int(t))
                continue
            what = "the frame number" if k == 0 else f"number {k + 1}"
            if k == 0 or not _DEC_RE.fullmatch(t):
                expected = "a whole number" if k == 0 else "an integer (or a decimal number)"
                raise DecodeError(f"{what} on the value line is {_excerpt(t)}; expected {expected}",
                                  source=source, line=no)
            v = float(t)
            if not (np.isfinite(v) and _INT32.min <= v <= _INT32.max):
                raise DecodeError(f"{what} on the value line, {_excerpt(t)}, is out of range",
                                  source=source, line=no)
            if decimal_line is None:
                decimal_line = no
            flat.append(int(np.rint(v)))
    if decimal_line is not None:
        warn("decimal", decimal_line, "decimal values are rounded to the nearest integer FAPU "
             "(half to even); the canonical form writes integers")
    counts = np.array(counts, np.int64)
    offsets = np.cumsum(counts) - counts
    if (counts == 0).any():   # a value line always has its frame number; blank lines are skipped
        r = int(np.flatnonzero(counts == 0)[0])
        raise DecodeError("empty value line", source=source, line=value_nos[r])
    big = [i for i, v in enumerate(flat) if abs(v) > 10 ** _MAX_TOKEN_CHARS]
    if big:
        r = int(np.searchsorted(offsets, big[0], side="right") - 1)
        raise DecodeError("a number is too large for a FAP value or frame number", source=source,
                          line=value_nos[r])
    return np.array(flat, dtype=np.int64), counts, offsets


# ---------------------------------------------------------------------------------- encoding
def _format_fps(fps: float) -> str:
    """Canonical frame-rate text: an integer without a point ("25"), else the shortest text
    that reads back to the same float ("29.97", "29.97002997002997")."""
    fps = float(fps)
    return str(int(fps)) if fps.is_integer() else repr(fps)


def encode_fap_text(seq: FapSequence) -> bytes:
    """The canonical text form of a sequence (spec/fap-text-format.md, "Canonical form").

    Parameters
    ----------
    seq : FapSequence
        ``values`` int32 (n, 68) FAPU; ``frame_numbers`` int64 (n,) non-negative (written as
        they are); FAP 1/2 written as their 4/6 sub-fields.

    Returns
    -------
    bytes
        ``2.1 <name> <fps> <n>`` then, per frame, 68 flags and the value line, each ending LF.

    Raises
    ------
    EncodeError
        A negative frame number, or a frame rate that is not a positive number.

    Warns
    -----
    FormatWarning
        When the name has to change to fit the header (whitespace becomes '_').
    """
    fps = float(seq.fps)
    if not (np.isfinite(fps) and fps > 0):
        raise EncodeError(f"frame rate {seq.fps!r} is not a positive number")
    fn = np.asarray(seq.frame_numbers, np.int64)
    if len(fn) and fn.min() < 0:
        r = int(np.argmax(fn < 0))
        raise EncodeError(f"row {r}: frame number {fn[r]} is negative; the text format has none")
    name = _header_name(seq.name)
    parts = [f"{CANONICAL_VERSION} {name} {_format_fps(fps)} {len(fn)}\n".encode("utf-8")]
    for s in range(0, len(fn), _ENCODE_CHUNK):
        e = s + _ENCODE_CHUNK
        parts.append(_encode_rows(fn[s:e], seq.mask[s:e], seq.values[s:e], seq.viseme[s:e],
                                  seq.expression[s:e]))
    return b"".join(parts)


def _header_name(name: str) -> str:
    # An empty name (a header-less file) becomes "fapkit", the default name of a sequence.
    clean = re.sub(r"[\s\x00-\x1f\x7f]+", "_", str(name).strip()) or "fapkit"
    if clean != name and name.strip():
        warnings.warn(FormatWarning(f"the header name {name!r} is written as {clean!r}: the "
                                    "canonical header has a name of one word, without control "
                                    "characters"), stacklevel=3)
    return clean


#: Bytes per mask line: 68 flags, 67 spaces, LF.
_MASK_LINE = 2 * spec.NUM_FAPS


def _encode_rows(fn, mask, values, viseme, expression) -> bytes:
    """Mask and value lines of some rows as bytes, with no per-value Python work.

    Every row becomes one fixed-width byte row: its mask line (136 bytes), then one slot per
    possible token (frame number, 4 viseme and 6 expression fields, 66 low-level FAPs), each
    holding the number right-aligned plus its separator. Absent tokens and the padding are
    NUL bytes, so dropping every NUL leaves exactly the canonical text, row after row.
    """
    n = len(fn)
    if n == 0:
        return b""
    mask = np.asarray(mask, bool)
    full = np.concatenate([fn[:, None], np.asarray(viseme, np.int64), np.asarray(expression, np.int64),
                           np.asarray(values, np.int64)[:, 2:]], axis=1)
    present = np.concatenate([np.ones((n, 1), bool), np.repeat(mask[:, :1], NUM_VISEME_FIELDS, 1),
                              np.repeat(mask[:, 1:2], NUM_EXPRESSION_FIELDS, 1), mask[:, 2:]], axis=1)
    full[~present] = 0
    neg = full < 0
    rest = np.abs(full)
    top = int(rest.max())
    n_digits = len(str(top))
    if top <= _INT32.max:
        rest = rest.astype(np.int32)          # int32 division is cheaper
    width = n_digits + int(neg.any())         # widest token; its separator follows
    n_tok = full.shape[1]
    cells = np.zeros((n, n_tok, width + 1), np.uint8)
    ndig = np.ones(rest.shape, np.int64)
    for k in range(n_digits):                 # digit k from the right, while there is one
        alive = rest > 0 if k else None
        rest, digit = np.divmod(rest, 10)
        ch = digit.astype(np.uint8)
        ch += ord("0")
        if k:
            ch *= alive
            ndig += alive
        cells[:, :, width - 1 - k] = ch
    r, c = np.nonzero(neg)
    cells[r, c, width - 1 - ndig[r, c]] = ord("-")
    cells[:, :, width] = ord(" ")
    cells[~present] = 0
    last = n_tok - 1 - np.argmax(present[:, ::-1], axis=1)
    cells[np.arange(n), last, width] = ord("\n")
    mchars = np.full((n, _MASK_LINE), ord(" "), np.uint8)
    mchars[:, 0::2] = mask.astype(np.uint8) + ord("0")
    mchars[:, -1] = ord("\n")
    rows = np.concatenate([mchars, cells.reshape(n, -1)], axis=1)
    return rows[rows != 0].tobytes()


# ---------------------------------------------------------------------------------- files
def read_fap_text(path_or_file, *, fps: float | None = None) -> FapSequence:
    """Read a text ``.fap`` file from a path or a file object (see ``decode_fap_text``)."""
    with open_source(path_or_file) as f:
        return decode_fap_text(f.read(), source=source_name(path_or_file), fps=fps)


def write_fap_text(seq: FapSequence, path_or_file) -> None:
    """Write the canonical text form to a path (atomically: temp file renamed into place) or to
    a file object."""
    data = encode_fap_text(seq)
    with atomic_output(path_or_file) as f:
        f.write(data)


class FapTextWriter(OutputWriter):
    """Streaming writer of the canonical text form: frames in, ``encode_fap_text`` bytes out.

    The output is byte-identical to ``encode_fap_text`` of the sequence of all frames written,
    but only a block of frames is held in memory. The header names the frame count, which is
    known only at the end, so the value section goes to an anonymous temporary file (in the
    output's folder for a path; kept in memory up to ``spool_bytes``) and ``close`` writes the
    header and copies it after. A path is written atomically (``fapkit._files.atomic_output``): the
    file appears only when ``close`` succeeds; ``abort`` (or an exception inside a ``with``
    block) leaves no file behind.

    Parameters
    ----------
    path_or_file : str, os.PathLike or binary file object
        Where the stream goes (a text file object gets the UTF-8 text).
    fps : float
        Frame rate (> 0), written as in ``encode_fap_text``.
    name : str or None
        Header name (whitespace becomes '_' with a ``FormatWarning``, as in ``encode_fap_text``);
        None: "fapkit".
    buffer_frames : int
        Frames gathered by ``write_frame`` before they are encoded.
    spool_bytes : int
        Value-section bytes kept in memory before the temporary file goes to disk.

    Raises
    ------
    EncodeError
        A frame rate that is not a positive number (at construction); a negative frame number
        (``write`` / ``write_frame``); a write after ``close``.

    This is the format's ``open_writer`` (``fapkit.io.registry.open_writer``).

    Examples
    --------
    >>> with FapTextWriter("out.fap", 30, "speech") as w:   # doctest: +SKIP
    ...     for chunk in chunks:                             # short FapSequences
    ...         w.write(chunk)
    """

    def __init__(self, path_or_file, fps: float, name: str | None = "fapkit", *,
                 buffer_frames: int = 4096, spool_bytes: int = 1 << 20):
        import os
        import tempfile

        f = float(fps)
        if not (np.isfinite(f) and f > 0):
            raise EncodeError(f"frame rate {fps!r} is not a positive number")
        self.fps = f
        self.name = _header_name("fapkit" if name is None else name)
        self.frames_written = 0
        self._target = path_or_file
        self._buffer_frames = max(1, int(buffer_frames))
        self._pending = []
        folder = None
        if isinstance(path_or_file, (str, os.PathLike)):
            from .._files import check_output
            check_output(path_or_file)         # refuse before any frame is computed
            folder = os.path.dirname(os.path.abspath(os.fspath(path_or_file)))
        self._body = tempfile.SpooledTemporaryFile(max_size=int(spool_bytes), mode="w+b",
                                                   dir=folder)
        self._closed = False

    # ---------------------------------------------------------------- frames in
    def write_frame(self, frame) -> None:
        """Append one frame (``stream.FapFrame``: mask bool (68,), values int (68,) FAPU,
        viseme int (4,), expression int (6,)); frames are written in the order given."""
        self._check_open()
        self._pending.append(frame)
        if len(self._pending) >= self._buffer_frames:
            self._encode_pending()

    def write(self, chunk: FapSequence) -> None:
        """Append all frames of a chunk, a FapSequence (its rate and name are not used: the
        writer's are)."""
        self._check_open()
        self._encode_pending()
        self._encode(chunk)

    def _encode_pending(self) -> None:
        if not self._pending:
            return
        fr, self._pending = self._pending, []
        self._encode(FapSequence.from_frames(fr, self.fps))

    def _encode(self, seq: FapSequence) -> None:
        fn, mask, values = seq.frame_numbers, seq.mask, seq.values
        viseme, expression = seq.viseme, seq.expression
        if len(fn) and fn.min() < 0:
            r = int(np.argmax(fn < 0))
            raise EncodeError(f"frame {self.frames_written + r}: frame number {fn[r]} is "
                              "negative; the text format has none")
        for s in range(0, len(fn), _ENCODE_CHUNK):
            e = s + _ENCODE_CHUNK
            self._body.write(_encode_rows(fn[s:e], mask[s:e], values[s:e], viseme[s:e],
                                          expression[s:e]))
        self.frames_written += len(fn)

    def _check_open(self) -> None:
        if self._closed:
            raise EncodeError("FapTextWriter: write after close")

    # ---------------------------------------------------------------- end
    def close(self) -> None:
        """Encode what is pending, then write header + value section to the target."""
        import shutil

        if self._closed:
            return
        try:
            self._encode_pending()
            header = f"{CANONICAL_VERSION} {self.name} {_format_fps(self.fps)} " \
                     f"{self.frames_written}\n".encode("utf-8")
            self._body.seek(0)
            with atomic_output(self._target) as out:
                out.write(header)
                shutil.copyfileobj(self._body, out, 1 << 20)
        finally:
            self._closed = True
            self._body.close()

    def abort(self) -> None:
        """Drop everything: nothing is written (a path is left as it was)."""
        self._closed = True
        self._pending = []
        self._body.close()


def sniff(head: bytes) -> bool:
    """True when leading bytes look like a text FAP stream (content, not the extension).

    That is: after comment and blank lines, a header ``<d.d> ... <number> <int>`` (or the lone
    number SEMAINE puts there) followed by a line of 68/69 flags, or a header-less flags line.
    ``head`` may end inside a line (the registry passes the first 4 KiB); a cut-off flags line
    counts when what is there is flags.
    """
    if head.startswith(_ELF_MAGIC) or b"\x00" in head:
        return False
    cut = not head.endswith((b"\n", b"\r"))
    rows = [ln.split() for ln in head.replace(b"\r", b"\n").split(b"\n")
            if ln.strip() and ln.lstrip()[:1] != b"#"]

    def flags(i):
        if i >= len(rows):
            return False
        tokens = rows[i]
        last = cut and i == len(rows) - 1
        need = min(len(tokens), spec.NUM_FAPS) if last else spec.NUM_FAPS
        return 0 < need <= len(tokens) and all(t in _FLAGS for t in tokens[:need])

    if not rows:
        return False
    if flags(0):
        return True
    t0 = [t.decode("latin-1") for t in rows[0]]
    is_header = (len(t0) >= 3 and _VERSION_RE.fullmatch(t0[0]) is not None
                 and _NUM_RE.fullmatch(t0[-2]) is not None and t0[-1].isdigit())
    is_lone = len(t0) == 1 and t0[0].isdigit()
    if is_header and len(rows) == 1 and not cut:
        return t0[-1] == "0"              # a header-only file: a stream of no frames
    return (is_header or is_lone) and flags(1)


def _reader(f, source="<stream>", **kw):
    return decode_fap_text(f.read(), source=source, **kw)


def _writer(seq, f, **kw):
    if kw:
        raise TypeError(f"the text .fap writer takes no options, got {', '.join(kw)}")
    f.write(encode_fap_text(seq))


register_format(Format("fap", (".fap",), sniff, _reader, _writer,
                       "MPEG-4 FAP text file (header, then mask and value lines per frame)",
                       open_writer=FapTextWriter))
