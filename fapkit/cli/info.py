"""``fapkit info FILE``: format, frame rate, frames, duration, FAPs used with min/max, warnings."""
from __future__ import annotations

import warnings

from .. import spec
from ..errors import FapkitWarning
from ._common import inspect_with_warnings, print_json


def register(sub) -> None:
    p = sub.add_parser("info", help="summarise a FAP stream (.fap text or .fba binary)",
                       description="Show a FAP stream's format, frame rate, frame count, duration, the "
                                   "FAPs it uses with their min/max, and any warnings from reading it. "
                                   "For .fba bitstreams also bit rate, I/P plane counts and fap_quant.")
    p.add_argument("file", metavar="FILE", help="a .fap or .fba file (the format is detected from the content)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def summarise(seq, fmt: str, warnings_: list, path=None, bitstream=None) -> dict:
    """The summary ``fapkit info`` prints, as a dict (JSON-ready).

    ``bitstream`` is the format's description of the encoding (``fba.stream_info``); when it
    is not given for an .fba ``path``, the file is decoded again to get it."""
    faps = []
    for k in seq.faps_used():
        f = spec.fap(k)
        col = seq.mask[:, f.index]
        entry = {"fap": k, "name": f.name, "unit": f.unit or None, "frames": int(col.sum())}
        if not f.is_high_level:
            vals = seq.values[col, f.index]
            entry.update(min=int(vals.min()), max=int(vals.max()))
        else:
            arr = seq.viseme if k == 1 else seq.expression
            used = sorted({int(v) for v in arr[col, 0]} | {int(v) for v in arr[col, 2 if k == 2 else 1]})
            entry["selected"] = used
        faps.append(entry)
    fn = seq.frame_numbers
    info = {"file": str(path) if path else None, "format": fmt, "name": seq.name, "fps": seq.fps,
            "frames": len(seq), "first_frame": int(fn[0]) if len(fn) else None,
            "last_frame": int(fn[-1]) if len(fn) else None, "duration_s": round(seq.duration, 6),
            "faps": faps, "warnings": warnings_}
    if bitstream is not None:
        info["bitstream"] = bitstream
    elif fmt == "fba" and path is not None:
        from ..io import fba
        # stream_info decodes the file again: its warnings are the ones reading gave, already
        # in ``warnings_``; shown twice they would look like two problems.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FapkitWarning)
            info["bitstream"] = fba.stream_info(path)
    return info


def run(args) -> int:
    # One read: the file may be a pipe (``cat x.fba | fapkit info /dev/stdin``).
    seq, fmt, warns, facts = inspect_with_warnings(args.file)
    info = summarise(seq, fmt, warns, args.file, bitstream=facts)
    if args.json:
        print_json(info)
        return 0
    print(f"{args.file}: {fmt}, {info['frames']} frames at {seq.fps:g} fps, {info['duration_s']:.3f} s"
          + (f" (frames {info['first_frame']}..{info['last_frame']})" if len(seq) else ""))
    if seq.name:
        print(f"  name: {seq.name}")
    bs = info.get("bitstream")
    if bs and not bs["i_planes"]:
        print(f"  bitstream: no planes ({bs['bits']} bits: start and end codes only)")
    elif bs:
        print(f"  bitstream: {bs['bit_rate']:.1f} bit/s ({bs['bits']} bits), {bs['i_planes']} I-planes, "
              f"{bs['p_planes']} P-planes, fap_quant {'/'.join(str(q) for q in bs['fap_quants'])}, "
              f"mask types {bs['mask_types']}, suggested_gender {bs['suggested_gender']}"
              + (f", time code {bs['time_code']}" if bs.get("time_code") else "")
              + (f", {bs['trailing_bytes']} trailing bytes" if bs.get("trailing_bytes") else ""))
    print(f"  {len(info['faps'])} FAPs used:")
    for e in info["faps"]:
        if "min" in e:
            print(f"    {e['fap']:>2} {e['name']:<22} {e['unit']:<5} {e['min']:>8} .. {e['max']:<8} "
                  f"in {e['frames']} frames")
        else:
            print(f"    {e['fap']:>2} {e['name']:<22} selects {e['selected']} in {e['frames']} frames")
    for w in warns:
        print(f"  warning: {w}")
    return 0


__all__ = ["register", "run", "summarise"]
