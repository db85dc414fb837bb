"""``fapkit info FILE``: format, frame rate, frames, duration, FAPs used with min/max, warnings."""
from __future__ import annotations

from ._common import print_json


def register(sub) -> None:
    p = sub.add_parser("info", help="summarise a FAP stream (.fap text or .fba binary)",
                       description="Show a FAP stream's format, frame rate, frame count, duration, the "
                                   "FAPs it uses with their min/max, and any warnings from reading it. "
                                   "For .fba bitstreams also bit rate, I/P plane counts and fap_quant.")
    p.add_argument("file", metavar="FILE", help="a .fap or .fba file (the format is detected from the content)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..describe import describe_file

    info = describe_file(args.file)
    if args.json:
        print_json(info)
        return 0
    print(f"{args.file}: {info['format']}, {info['frames']} frames at {info['fps']:g} fps, "
          f"{info['duration_s']:.3f} s"
          + (f" (frames {info['first_frame']}..{info['last_frame']})" if info["frames"] else ""))
    if info["name"]:
        print(f"  name: {info['name']}")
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
    for w in info["warnings"]:
        print(f"  warning: {w}")
    return 0


__all__ = ["register", "run"]
