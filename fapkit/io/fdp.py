"""Feature-point files: Xface ``.fdp`` XML, and fapkit's own feature-point file.

* **Xface ``.fdp``** (fap-text-format.md 2.1): ``<xfdp>`` root, ``<head>`` with ``<file
  version="0.2"/>`` and ``<fapu ES0 ENS0 IRISD0 MNS0 MW0>`` (neutral distances in model units),
  and ``<fdp name="2.1" index="2395" affects="alice.wrl_3">`` elements that bind a feature point
  to a vertex of a submesh, with ``<indices>`` (its region of influence) and ``<influence
  fap="N" type=... weight=...>`` children whose ``fap`` is **0-based** (``fap="2"`` is FAP 3).
* **fapkit's feature-point file** (spec/feature-point-file.md): a text file, easy to write by
  hand, that gives each feature point's coordinates on the neutral face in model units
  (optionally its vertex index and submesh), plus the FAPU those points imply, written as a
  check.

``read_fdp`` tells the two apart by content. Both give a ``FeaturePointSet``.
"""
from __future__ import annotations

import math
import re
import warnings
import xml.parsers.expat
from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import DecodeError, FaceModelError, FormatWarning, SpecLookupError
from ..fapu import DISTANCE_FAPUS, FapuValues
from .._files import atomic_output, open_source, source_name
from .registry import register_not_a_stream

#: First word of fapkit's own feature-point file, followed by the format version.
MAGIC = "fapkit-feature-points"
FORMAT_VERSION = 1
#: Xface's loader accepts only this file version (XF FDPLoader.cpp).
XFACE_FILE_VERSION = "0.2"
#: Relative difference between a file's FAPU line and the FAPU of its points that is taken as
#: rounding by a hand-written file rather than a disagreement.
FAPU_CHECK_RTOL = 1e-3

__all__ = ["FeaturePointSet", "FdpBinding", "read_fdp", "write_feature_points",
           "decode_feature_points", "encode_feature_points", "MAGIC"]


@dataclass(frozen=True)
class FdpBinding:
    """One Xface ``<fdp>`` element: a feature point bound to a vertex of a submesh.

    Attributes
    ----------
    name : str
        Feature point "group.index", e.g. "2.1".
    submesh : str
        The ``affects`` attribute (submesh name, e.g. "alice.wrl_3").
    vertex : int
        0-based vertex index in that submesh.
    region : ndarray, int64 (k,)
        Vertex indices of the region of influence (``<indices>``), possibly empty.
    influences : tuple of (int, str, float)
        ``(fap, type, weight)`` with ``fap`` the **1-based** FAP number (the file's 0-based
        attribute plus one), ``type`` e.g. "RaisedCosInfluenceSph", ``weight`` unitless.
    line : int
        Line of the element in the file.
    """

    name: str
    submesh: str
    vertex: int
    region: np.ndarray
    influences: tuple
    line: int = 0


@dataclass
class FeaturePointSet:
    """Feature points of one neutral face.

    Attributes
    ----------
    points : dict[str, ndarray float64 (3,)]
        Feature point "g.n" -> (x, y, z) in model units on the neutral face (x to the face's
        left, y up, z forward). Empty for Xface files, which give vertex indices only.
    vertex_indices : dict[str, int]
        Feature point -> 0-based vertex index (in ``meshes[fp]`` for Xface files). When a file
        binds one point to several submeshes, the first binding is kept here; ``bindings``
        has all of them.
    fapu : FapuValues or None
        From the file's FAPU distances (Xface ``<fapu>``), or computed from ``points``; None
        when neither is available.
    source : str
        File name the set was read from (or how it was made).
    meshes : dict[str, str]
        Feature point -> submesh the vertex index refers to (Xface ``affects``).
    bindings : tuple of FdpBinding
        Every ``<fdp>`` element of an Xface file, in file order (empty otherwise).
    """

    points: dict = field(default_factory=dict)
    vertex_indices: dict = field(default_factory=dict)
    fapu: FapuValues | None = None
    source: str = "<memory>"
    meshes: dict = field(default_factory=dict)
    bindings: tuple = ()

    @classmethod
    def from_points(cls, points, vertex_indices=None, meshes=None,
                    source: str = "<points>") -> "FeaturePointSet":
        """From coordinates ``{"3.1": (x, y, z), ...}`` in model units.

        The FAPU is computed from the points (``FapuValues.from_feature_points``) when the
        points it needs are there, else left as None. Unknown feature-point names raise
        ``SpecLookupError``; coordinates must be 3 finite numbers (``FaceModelError``).
        """
        pts = {}
        for name, xyz in points.items():
            fp = spec.feature_point(name).name
            arr = np.asarray(xyz, dtype=np.float64).reshape(-1)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise FaceModelError(f"feature point {fp}: expected 3 finite coordinates, got {xyz!r}")
            pts[fp] = arr
        vertex = {}
        for name, index in (vertex_indices or {}).items():
            if int(index) != index or index < 0:
                raise FaceModelError(f"feature point {name}: vertex index {index!r} is not a "
                                     "non-negative integer")
            vertex[spec.feature_point(name).name] = int(index)
        mesh = {spec.feature_point(name).name: str(m) for name, m in (meshes or {}).items()}
        return cls(points=_sorted(pts), vertex_indices=_sorted(vertex),
                   fapu=_fapu_from_points(pts), source=source, meshes=_sorted(mesh))

    def names(self) -> list:
        """Feature points that have coordinates or a vertex index, in the standard's order."""
        return sorted(set(self.points) | set(self.vertex_indices), key=spec.feature_point_key)

    def as_array(self, names=None) -> np.ndarray:
        """Coordinates of ``names`` (default: all points with coordinates), float64 (k, 3),
        model units."""
        names = list(self.points) if names is None else list(names)
        return np.array([self.points[n] for n in names], dtype=np.float64).reshape(-1, 3)


def _sorted(d: dict) -> dict:
    return {k: d[k] for k in sorted(d, key=spec.feature_point_key)}


def _fapu_needed() -> set:
    need = set()
    for n in DISTANCE_FAPUS:
        u = spec.fapu(n)
        need |= {u.point_a, u.point_b}
    return need


def _fapu_from_points(points: dict) -> FapuValues | None:
    if not _fapu_needed() <= set(points):
        return None
    return FapuValues.from_feature_points(points)


# ---------------------------------------------------------------------------------- reading
def read_fdp(path_or_file) -> FeaturePointSet:
    """Read an Xface ``.fdp`` XML file or a fapkit feature-point file (told apart by content).

    Parameters
    ----------
    path_or_file : str, os.PathLike, bytes or file object

    Returns
    -------
    FeaturePointSet

    Raises
    ------
    DecodeError
        Malformed XML or text (with the file and line), or a file that is neither format.

    Warns
    -----
    FormatWarning
        Unknown feature-point names (e.g. visage's non-standard group 12) are skipped; an
        Xface file version other than 0.2; a FAPU line that disagrees with the points.
    """
    with open_source(path_or_file) as f:
        data = f.read()
    source = source_name(path_or_file)
    if isinstance(data, str):
        data = data.encode("utf-8")
    head = data.lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith(b"<"):
        return decode_xface_fdp(data, source=source)
    first = next((ln.strip() for ln in head.splitlines()
                  if ln.strip() and not ln.lstrip().startswith(b"#")), b"")
    if first.split()[:1] == [MAGIC.encode()]:
        return decode_feature_points(data, source=source)
    raise DecodeError(f"neither an Xface .fdp XML file (starts with '<') nor a fapkit feature-point "
                      f"file (first line '{MAGIC} {FORMAT_VERSION}')", source=source, line=1)


class _Node:
    __slots__ = ("tag", "attrs", "line", "children", "text")

    def __init__(self, tag, attrs, line):
        self.tag, self.attrs, self.line = tag, attrs, line
        self.children, self.text = [], []

    def find(self, tag):
        return next((c for c in self.children if c.tag == tag), None)


def _parse_xml(data: bytes, source: str) -> _Node:
    """A small element tree with line numbers (expat), so errors can name the line."""
    parser = xml.parsers.expat.ParserCreate()
    root = _Node("", {}, 0)
    stack = [root]

    def start(tag, attrs):
        node = _Node(tag, attrs, parser.CurrentLineNumber)
        stack[-1].children.append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    def chars(text):
        stack[-1].text.append(text)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise DecodeError(f"malformed XML: {xml.parsers.expat.ErrorString(exc.code)} (column "
                          f"{exc.offset + 1})", source=source, line=exc.lineno) from None
    except LookupError as exc:   # an encoding="..." that Python does not know
        raise DecodeError(f"malformed XML: {exc}", source=source, line=1) from None
    if not root.children:
        raise DecodeError("no XML element", source=source, line=1)
    return root.children[0]


def _number(node: _Node, attr: str, source: str, kind=float, required=True):
    text = node.attrs.get(attr)
    if text is None:
        if not required:
            return None
        raise DecodeError(f"<{node.tag}> has no {attr} attribute", source=source, line=node.line)
    try:
        value = kind(text.strip())
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise DecodeError(f"<{node.tag} {attr}={text!r}>: expected {what}", source=source,
                          line=node.line) from None
    if kind is float and not math.isfinite(value):
        raise DecodeError(f"<{node.tag} {attr}={text!r}>: expected a finite number", source=source,
                          line=node.line)
    return value


def decode_xface_fdp(data: bytes, source: str = "<bytes>") -> FeaturePointSet:
    """Decode Xface ``.fdp`` XML (see the module docstring); use ``read_fdp`` for files."""
    root = _parse_xml(data, source)
    if root.tag != "xfdp":
        raise DecodeError(f"the root element is <{root.tag}>, expected <xfdp> (an Xface FDP file)",
                          source=source, line=root.line)
    head = root.find("head")
    fapu = None
    if head is not None:
        ver = head.find("file")
        version = ver.attrs.get("version") if ver is not None else None
        if version != XFACE_FILE_VERSION:
            warnings.warn(FormatWarning(
                f"{source}, line {(ver or head).line}: Xface FDP file version {version!r}; Xface "
                f"reads only {XFACE_FILE_VERSION} (read anyway)"), stacklevel=3)
        node = head.find("fapu")
        if node is not None:
            d = {n: _number(node, f"{n}0", source) for n in DISTANCE_FAPUS}
            fapu = FapuValues.from_distances(d["IRISD"], d["ES"], d["ENS"], d["MNS"], d["MW"])
    bindings, vertex, meshes = [], {}, {}
    unknown = []
    for node in root.children:
        if node.tag != "fdp":
            continue
        name = node.attrs.get("name")
        if name is None:
            raise DecodeError("<fdp> has no name attribute (a feature point such as 2.1)",
                              source=source, line=node.line)
        try:
            name = spec.feature_point(name).name
        except SpecLookupError:
            unknown.append((name, node.line))
            continue
        index = _number(node, "index", source, int)
        if index < 0:
            raise DecodeError(f"<fdp name={name!r} index={index}>: a vertex index is not negative",
                              source=source, line=node.line)
        submesh = node.attrs.get("affects", "")
        region = np.zeros(0, np.int64)
        influences = []
        for child in node.children:
            if child.tag == "indices":
                text = "".join(child.text).split()
                try:
                    region = np.array([int(t) for t in text], dtype=np.int64)
                except ValueError:
                    raise DecodeError(f"<indices> of feature point {name}: expected vertex indices "
                                      "(integers)", source=source, line=child.line) from None
            elif child.tag == "influence":
                fap0 = _number(child, "fap", source, int)
                # The attribute is 0-based (fap="2" on FP 2.1 is open_jaw, FAP 3):
                # fap-text-format.md 2.1.
                if not 0 <= fap0 < spec.NUM_FAPS:
                    raise DecodeError(f"<influence fap={fap0}>: expected a 0-based FAP index "
                                      f"0..{spec.NUM_FAPS - 1}", source=source, line=child.line)
                weight = _number(child, "weight", source, float, required=False)
                influences.append((fap0 + 1, child.attrs.get("type", ""),
                                   0.0 if weight is None else weight))
        bindings.append(FdpBinding(name, submesh, index, region, tuple(influences), node.line))
        vertex.setdefault(name, index)
        meshes.setdefault(name, submesh)
    if unknown:
        names = ", ".join(n for n, _ in unknown)
        warnings.warn(FormatWarning(
            f"{source}, line {unknown[0][1]}: {len(unknown)} <fdp> element(s) name feature points "
            f"the standard does not define ({names}; visage uses a non-standard group 12); "
            "skipped"), stacklevel=3)
    return FeaturePointSet(points={}, vertex_indices=_sorted(vertex), fapu=fapu, source=source,
                           meshes=_sorted(meshes), bindings=tuple(bindings))


# ---------------------------------------------------------------------------------- fapkit's file
_KV_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=(\S+)$")


def decode_feature_points(data, source: str = "<bytes>") -> FeaturePointSet:
    """Decode fapkit's feature-point file (spec/feature-point-file.md); see ``read_fdp``."""
    if isinstance(data, (bytes, bytearray)):
        try:
            text = bytes(data).decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise DecodeError(f"not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start})",
                              source=source, line=data.count(b"\n", 0, exc.start) + 1) from None
    else:
        text = str(data)
    points, vertex, meshes = {}, {}, {}
    file_fapu, fapu_line = None, None
    unknown = []
    seen_magic = False
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if not seen_magic:
            if words[0] != MAGIC or len(words) != 2 or words[1] != str(FORMAT_VERSION):
                raise DecodeError(f"expected the first line '{MAGIC} {FORMAT_VERSION}', got {line!r}",
                                  source=source, line=lineno)
            seen_magic = True
            continue
        if words[0] == "fapu":
            file_fapu, fapu_line = _parse_fapu_line(words[1:], source, lineno), lineno
            continue
        name = words[0]
        try:
            name = spec.feature_point(name).name
        except SpecLookupError:
            if re.fullmatch(r"[0-9]+\.[0-9]+", name):
                unknown.append((name, lineno))
                continue
            raise DecodeError(f"expected a feature point 'group.index' (e.g. 2.1) or 'fapu', got "
                              f"{name!r}", source=source, line=lineno) from None
        if name in points or name in vertex:
            raise DecodeError(f"feature point {name} is given twice", source=source, line=lineno)
        coords, options = [], {}
        for w in words[1:]:
            m = _KV_RE.match(w)
            if m:
                options[m.group(1)] = m.group(2)
            elif options:
                raise DecodeError(f"feature point {name}: coordinates come before key=value "
                                  f"options, got {w!r}", source=source, line=lineno)
            else:
                coords.append(w)
        if coords:
            try:
                xyz = np.array([float(c) for c in coords], dtype=np.float64)
            except ValueError:
                xyz = None
            if xyz is None or xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
                raise DecodeError(f"feature point {name}: expected 3 coordinates x y z (model "
                                  f"units), got {' '.join(coords)!r}", source=source, line=lineno)
            points[name] = xyz
        for key, value in options.items():
            if key == "vertex":
                if not value.isdigit():
                    raise DecodeError(f"feature point {name}: vertex={value!r} is not a "
                                      "non-negative integer", source=source, line=lineno)
                vertex[name] = int(value)
            elif key == "mesh":
                meshes[name] = value
            else:
                raise DecodeError(f"feature point {name}: unknown option {key!r} (known: vertex=, "
                                  "mesh=)", source=source, line=lineno)
        if not coords and name not in vertex:
            raise DecodeError(f"feature point {name}: expected coordinates x y z and/or vertex=N",
                              source=source, line=lineno)
    if not seen_magic:
        raise DecodeError(f"empty file: expected the first line '{MAGIC} {FORMAT_VERSION}'",
                          source=source, line=1)
    if unknown:
        warnings.warn(FormatWarning(
            f"{source}, line {unknown[0][1]}: {len(unknown)} feature point(s) the standard does "
            f"not define ({', '.join(n for n, _ in unknown)}); skipped"), stacklevel=3)
    fapu = _fapu_from_points(points)
    if fapu is None:
        fapu = file_fapu
    elif file_fapu is not None:
        got, want = file_fapu.distances(), fapu.distances()
        off = [k for k in want if not math.isclose(got[k], want[k], rel_tol=FAPU_CHECK_RTOL)]
        if off:
            detail = ", ".join(f"{k} {got[k]:.6g} vs {want[k]:.6g}" for k in off)
            warnings.warn(FormatWarning(
                f"{source}, line {fapu_line}: the fapu line disagrees with the FAPU the points "
                f"imply ({detail}); the points are used"), stacklevel=3)
    return FeaturePointSet(points=_sorted(points), vertex_indices=_sorted(vertex), fapu=fapu,
                           source=source, meshes=_sorted(meshes))


def _parse_fapu_line(words, source, lineno) -> FapuValues:
    vals = {}
    for w in words:
        m = _KV_RE.match(w)
        key = m.group(1) if m else None
        if key not in {f"{n}0" for n in DISTANCE_FAPUS}:
            raise DecodeError(f"fapu line: expected IRISD0= ES0= ENS0= MNS0= MW0=, got {w!r}",
                              source=source, line=lineno)
        try:
            vals[key] = float(m.group(2))
        except ValueError:
            raise DecodeError(f"fapu line: {w!r} is not a number", source=source,
                              line=lineno) from None
    missing = [f"{n}0" for n in DISTANCE_FAPUS if f"{n}0" not in vals]
    if missing:
        raise DecodeError(f"fapu line: missing {', '.join(missing)}", source=source, line=lineno)
    return FapuValues.from_distances(*(vals[f"{n}0"] for n in ("IRISD", "ES", "ENS", "MNS", "MW")))


# ---------------------------------------------------------------------------------- writing
def _num(x: float) -> str:
    """Shortest text that reads back to the same float; integers without a point."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def encode_feature_points(fps: FeaturePointSet) -> bytes:
    """fapkit's feature-point file for a set (spec/feature-point-file.md), UTF-8 bytes."""
    out = [f"{MAGIC} {FORMAT_VERSION}",
           "# feature point, x y z on the neutral face in model units (x to the face's left, y up,",
           "# z forward), then optional vertex=N (0-based) and mesh=NAME",
           f"# source: {fps.source}"]
    for name in fps.names():
        words = [name]
        if name in fps.points:
            words += [_num(v) for v in fps.points[name]]
        if name in fps.vertex_indices:
            words.append(f"vertex={int(fps.vertex_indices[name])}")
        if name in fps.meshes and fps.meshes[name]:
            mesh = str(fps.meshes[name])
            if re.search(r"\s|#", mesh):
                raise FaceModelError(f"feature point {name}: mesh name {mesh!r} has blanks or '#', "
                                     "which the file cannot hold")
            words.append(f"mesh={mesh}")
        out.append(" ".join(words))
    fapu = _fapu_from_points(fps.points) or fps.fapu
    if fapu is not None:
        d = fapu.distances()
        origin = "the points" if _fapu_from_points(fps.points) else "the source file"
        out.append(f"# FAPU distances in model units (from {origin}); a check when read back")
        out.append("fapu " + " ".join(f"{k}={_num(d[k])}" for k in
                                      ("IRISD0", "ES0", "ENS0", "MNS0", "MW0")))
    return ("\n".join(out) + "\n").encode("utf-8")


def write_feature_points(fps: FeaturePointSet, path_or_file) -> None:
    """Write fapkit's feature-point file to a path (atomically) or a binary file object."""
    data = encode_feature_points(fps)
    with atomic_output(path_or_file) as f:
        f.write(data)


def _sniff_xface(head: bytes) -> bool:
    return head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"<") and b"<xfdp" in head


def _sniff_points(head: bytes) -> bool:
    first = next((ln.strip() for ln in head.splitlines()
                  if ln.strip() and not ln.lstrip().startswith(b"#")), b"")
    return first.split()[:1] == [MAGIC.encode()]


# Reading one of these as a FAP stream says what it is and where it belongs (registry).
register_not_a_stream(_sniff_xface, "this is an Xface .fdp face definition (the feature points of "
                      "a face), not a FAP stream; it is used as the face: validate --face, render "
                      "--face-points")
register_not_a_stream(_sniff_points, "this is a fapkit feature-point file (the feature points of a "
                      "face), not a FAP stream; it is used as the face: validate --face, render "
                      "--face-points")
