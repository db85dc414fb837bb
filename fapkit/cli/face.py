"""``fapkit face``: export the generic head, or print what a head file holds."""
from __future__ import annotations

import argparse

from ..errors import ArgumentError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "face", help="export the generic head or show a head's counts and FAPU",
        description="Work with head models: 'export' writes fapkit's generic head (neutral, with its "
                    "84 MPEG-4 feature points in a .fpt file beside it) for other tools; 'info' prints "
                    "vertex and triangle counts and the FAPU of the generic head or of a head file.")
    sub = p.add_subparsers(dest="face_command", metavar="ACTION")
    e = sub.add_parser("export", help="write the generic head as .glb, .obj or .ply (+ .fpt feature points)",
                       description="Write fapkit's generic head, neutral, with per-vertex colours; its feature "
                                   "points go to a .fpt file with the same name.")
    e.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output file: head.glb, head.obj or head.ply")
    e.add_argument("--face", metavar="MESH", help="export this head (mesh file; its .fpt/.fdp beside it) instead of the generic one")
    e.add_argument("--no-feature-points", action="store_true", help="do not write the .fpt file")
    e.set_defaults(func=run_export)
    i = sub.add_parser("info", help="print vertex/triangle counts and FAPU of a head",
                       description="Print counts, parts, FAPU and unsupported FAPs of the generic head, or of "
                                   "FILE (a mesh with its feature-point file beside it, or a CANDIDE .wfm).")
    i.add_argument("file", nargs="?", metavar="FILE", help="head mesh (default: the generic head)")
    i.add_argument("--feature-points", metavar="FILE", help="feature-point file (.fpt or Xface .fdp) for FILE")
    i.set_defaults(func=run_info)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _head(path=None, fp=None):
    if path is None:
        from ..face import generic_head
        return generic_head()
    from ..face import load_head
    return load_head(path, feature_points=fp)


def run_export(args: argparse.Namespace) -> int:
    from ..face import export_head
    head = _head(args.face)
    written = export_head(head, args.output, feature_points=not args.no_feature_points)
    for w in written:
        print(w)
    return 0


def run_info(args: argparse.Namespace) -> int:
    if args.feature_points and not args.file:
        raise ArgumentError("--feature-points goes with FILE (the generic head has its own)")
    head = _head(args.file, args.feature_points)
    info = head.info()
    print(f"head: {info['name']}")
    print(f"vertices: {info['vertices']}")
    print(f"triangles: {info['triangles']}")
    print(f"feature points: {info['feature_points']} of 84")
    if info["parts"]:
        print("parts: " + ", ".join(f"{k} ({v})" for k, v in info["parts"].items()))
    print("FAPU (neutral distances, model units; one FAPU = distance / 1024):")
    for k, v in info["fapu"].items():
        print(f"  {k} = {v:.4g}")
    if info["unsupported_faps"]:
        print("FAPs this head cannot show: " + ", ".join(info["unsupported_faps"]))
    return 0
