"""Feature-point files: Xface .fdp XML and fapkit's own feature-point file."""
import io
import warnings
from pathlib import Path

import numpy as np
import pytest

from fapkit.errors import DecodeError, FaceModelError, FormatWarning, SpecLookupError
from fapkit.fapu import FapuValues
from fapkit.io.fdp import (MAGIC, FeaturePointSet, decode_feature_points, encode_feature_points,
                           read_fdp, write_feature_points)

DATA = Path(__file__).resolve().parents[1] / "data" / "fdp"
CORPUS = Path(__file__).resolve().parents[2] / ".." / "shared" / "fap_corpus"
ALICE = CORPUS / "bestdpf_xface-new__Faces_alice_alice.fdp"


def silent(fn, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("error", FormatWarning)
        return fn(*args)


# ------------------------------------------------------------------ Xface XML
def test_xface_minimal():
    s = silent(read_fdp, DATA / "xface_min.fdp")
    assert s.points == {}
    assert s.vertex_indices == {"2.1": 2395, "2.2": 720, "8.2": 2808}
    assert s.meshes == {"2.1": "head.wrl_3", "2.2": "head.wrl_3", "8.2": "head.wrl_3"}
    assert s.fapu == FapuValues.from_distances(16, 68, 50, 30, 52)
    assert s.fapu.distances() == {"IRISD0": 16, "ES0": 68, "ENS0": 50, "MNS0": 30, "MW0": 52}
    assert s.source == str(DATA / "xface_min.fdp")
    # every <fdp>, including the second binding of 2.1 (on the lower teeth)
    assert [(b.name, b.submesh, b.vertex) for b in s.bindings] == [
        ("2.1", "head.wrl_3", 2395), ("2.2", "head.wrl_3", 720), ("8.2", "head.wrl_3", 2808),
        ("2.1", "head.wrl_5", 0)]
    assert s.bindings[0].region.tolist() == [0, 1, 2, 78]
    # the fap attribute is 0-based: fap="2" is FAP 3 (open_jaw)
    assert s.bindings[0].influences == ((3, "RaisedCosInfluenceSph", 0.3),)
    assert s.bindings[1].influences == ((4, "RaisedCosInfluenceWaveY", 0.25),
                                        (17, "RaisedCosInfluenceSph", 0.2))
    assert s.bindings[2].influences == () and s.bindings[2].region.tolist() == []
    assert s.bindings[1].line == 20


def test_xface_unknown_points_warn_once_and_are_skipped():
    with pytest.warns(FormatWarning, match=r"line 8: 2 <fdp> element\(s\) name feature points the "
                                           r"standard does not define \(12.3, 12.7"):
        s = read_fdp(DATA / "xface_group12.fdp")
    assert s.vertex_indices == {"3.5": 10}


def test_xface_malformed_xml_names_file_and_line():
    with pytest.raises(DecodeError, match=r"xface_broken.fdp, line 5: malformed XML: mismatched tag") as e:
        read_fdp(DATA / "xface_broken.fdp")
    assert e.value.line == 5


@pytest.mark.parametrize("xml, match", [
    (b"<root/>", "root element is <root>, expected <xfdp>"),
    (b"<xfdp><head><file version='0.2'/><fapu ES0='1' ENS0='1' IRISD0='1' MNS0='1'/></head></xfdp>",
     "<fapu> has no MW0 attribute"),
    (b"<xfdp><head><file version='0.2'/><fapu ES0='a' ENS0='1' IRISD0='1' MNS0='1' MW0='1'/></head>"
     b"</xfdp>", "<fapu ES0='a'>: expected a number"),
    (b"<xfdp><fdp index='1'/></xfdp>", "<fdp> has no name attribute"),
    (b"<xfdp><fdp name='2.1' index='x'/></xfdp>", "expected an integer"),
    (b"<xfdp><fdp name='2.1' index='-4'/></xfdp>", "a vertex index is not negative"),
    (b"<xfdp><fdp name='2.1' index='1'><influence fap='68' weight='1'/></fdp></xfdp>",
     "expected a 0-based FAP index 0..67"),
    (b"<xfdp><fdp name='2.1' index='1'><indices>1 two</indices></fdp></xfdp>",
     "expected vertex indices"),
    (b"<xfdp>", "malformed XML: no element found"),
    (b'<?xml version="1.0" encoding="UTF-8e"?><xfdp/>', "malformed XML: unknown encoding"),
])
def test_xface_error_paths(xml, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FormatWarning)
        with pytest.raises(DecodeError, match=match) as e:
            read_fdp(xml)
    assert e.value.source == "<bytes>" and e.value.line == 1


def test_xface_version_warning():
    xml = b"<xfdp><head><file version='0.3'/></head><fdp name='2.1' index='3'/></xfdp>"
    with pytest.warns(FormatWarning, match="file version '0.3'; Xface reads only 0.2"):
        s = read_fdp(xml)
    assert s.vertex_indices == {"2.1": 3} and s.fapu is None


@pytest.mark.skipif(not ALICE.exists(), reason="../shared/fap_corpus not present")
def test_corpus_alice():
    s = silent(read_fdp, ALICE)
    # <fapu ENS0="51" ES0="69" IRISD0="16" MNS0="30" MW0="50"/>
    assert s.fapu.distances() == {"IRISD0": 16, "ES0": 69, "ENS0": 51, "MNS0": 30, "MW0": 50}
    assert len(s.bindings) == 35
    assert len(s.vertex_indices) == 33            # 2.1 and 3.1 are bound twice
    assert s.vertex_indices["2.1"] == 2395 and s.meshes["2.1"] == "alice.wrl_3"
    assert s.vertex_indices["3.1"] == 2585 and s.vertex_indices["8.8"] == 4547
    assert s.meshes["3.5"] == "alice.wrl_1" and s.vertex_indices["3.5"] == 19
    twice = [(b.submesh, b.vertex) for b in s.bindings if b.name == "3.1"]
    assert twice == [("alice.wrl_3", 2585), ("alice.wrl_1", 123)]
    by_name = {b.name: b for b in s.bindings}
    assert by_name["2.10"].influences == ((18, "RaisedCosInfluenceSph", 0.0),)   # depress_chin
    assert [i[0] for i in by_name["2.2"].influences] == [4, 17]
    assert by_name["2.1"].region[:5].tolist() == [0, 1, 2, 3, 4]   # the last 2.1 (wrl_5) binding
    first_21 = next(b for b in s.bindings if b.name == "2.1")
    assert first_21.region[:5].tolist() == [0, 1, 2, 78, 104]
    # fapkit's own file keeps what it can hold: vertex indices, meshes, FAPU
    back = silent(read_fdp, encode_feature_points(s))
    assert back.vertex_indices == s.vertex_indices and back.meshes == s.meshes
    assert back.fapu == s.fapu


# ------------------------------------------------------------------ fapkit's file
def test_own_file():
    s = silent(read_fdp, DATA / "face.fpt")
    assert list(s.points) == ["2.1", "2.2", "3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "8.3", "8.4",
                              "9.15"]
    assert s.points["3.1"].tolist() == [32, 36, 8] and s.points["3.1"].dtype == np.float64
    assert s.vertex_indices == {"2.1": 12, "3.1": 40, "10.1": 77}
    assert s.meshes == {"3.1": "eye_l"}
    assert s.fapu.distances() == pytest.approx({"IRISD0": 12, "ES0": 64, "ENS0": 50, "MNS0": 30,
                                                "MW0": 50})


def test_own_file_round_trip_is_exact(tmp_path):
    s = silent(read_fdp, DATA / "face.fpt")
    p = tmp_path / "face.fpt"
    write_feature_points(s, p)
    back = silent(read_fdp, p)
    assert back.points.keys() == s.points.keys()
    assert all(np.array_equal(back.points[k], s.points[k]) for k in s.points)
    assert (back.vertex_indices, back.meshes, back.fapu) == (s.vertex_indices, s.meshes, s.fapu)
    text = p.read_text()
    assert text.startswith(f"{MAGIC} 1\n")
    assert "\n3.1 32 36 8 vertex=40 mesh=eye_l\n" in text
    assert "\n10.1 vertex=77\n" in text
    assert text.endswith("fapu IRISD0=12 ES0=64 ENS0=50 MNS0=30 MW0=50\n")
    assert [x.name for x in tmp_path.iterdir()] == ["face.fpt"]   # no temp file left


def test_from_points_and_random_round_trip():
    rng = np.random.default_rng(3)
    pts = {name: rng.normal(size=3) * 50 for name in
           ("3.1", "3.3", "3.5", "3.6", "9.15", "2.2", "8.3", "8.4", "11.6")}
    s = FeaturePointSet.from_points(pts, vertex_indices={"11.6": 9})
    assert s.fapu == FapuValues.from_feature_points(pts)
    out = io.BytesIO()
    write_feature_points(s, out)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FormatWarning)   # the fapu check line must agree exactly
        back = read_fdp(out.getvalue())
    assert all(np.array_equal(back.points[k], s.points[k]) for k in pts)
    assert back.fapu == s.fapu and back.vertex_indices == {"11.6": 9}
    assert FeaturePointSet.from_points({"2.1": (0, 0, 0)}).fapu is None
    with pytest.raises(SpecLookupError):
        FeaturePointSet.from_points({"12.3": (0, 0, 0)})
    with pytest.raises(FaceModelError, match="3 finite coordinates"):
        FeaturePointSet.from_points({"2.1": (0, 0)})
    with pytest.raises(FaceModelError, match="not a non-negative integer"):
        FeaturePointSet.from_points({}, vertex_indices={"2.1": -3})
    with pytest.raises(SpecLookupError):
        FeaturePointSet.from_points({}, vertex_indices={"12.1": 3})


def test_own_file_fapu_mismatch_warns_and_points_win():
    with pytest.warns(FormatWarning, match=r"line 10: the fapu line disagrees .*ES0 60 vs 64"):
        s = read_fdp(DATA / "face_mismatch.fpt")
    assert s.fapu.distances()["ES0"] == 64


def test_own_file_fapu_line_alone():
    s = silent(read_fdp, DATA / "face_fapu_only.fpt")
    assert s.points == {} and s.vertex_indices == {"2.1": 5}
    assert s.fapu == FapuValues.from_distances(16, 69, 51, 30, 50)


def test_own_file_unknown_point_warns():
    with pytest.warns(FormatWarning, match=r"line 3: 1 feature point\(s\) the standard does not "
                                           r"define \(12.3\); skipped"):
        s = read_fdp(DATA / "face_group12.fpt")
    assert list(s.points) == ["2.1"]


@pytest.mark.parametrize("text, line, match", [
    ("fapkit-feature-points 2\n", 1, "expected the first line 'fapkit-feature-points 1'"),
    (f"{MAGIC} 1\n2.1 0 -95\n", 2, "feature point 2.1: expected 3 coordinates"),
    (f"{MAGIC} 1\n2.1 0 -95 x\n", 2, "expected 3 coordinates"),
    (f"{MAGIC} 1\n2.1 0 0 nan\n", 2, "expected 3 coordinates"),
    (f"{MAGIC} 1\nchin 0 0 0\n", 2, "expected a feature point 'group.index'"),
    (f"{MAGIC} 1\n2.1 0 0 0\n2.1 1 1 1\n", 3, "feature point 2.1 is given twice"),
    (f"{MAGIC} 1\n2.1 0 0 0 vertex=-1\n", 2, "vertex='-1' is not a non-negative integer"),
    (f"{MAGIC} 1\n2.1 0 0 0 colour=red\n", 2, "unknown option 'colour'"),
    (f"{MAGIC} 1\n2.1 vertex=1 0 0 0\n", 2, "coordinates come before key=value options"),
    (f"{MAGIC} 1\n2.1\n", 2, "expected coordinates x y z and/or vertex=N"),
    (f"{MAGIC} 1\nfapu IRISD0=1 ES0=1\n", 2, "fapu line: missing ENS0, MNS0, MW0"),
    (f"{MAGIC} 1\nfapu IRISD0=1 ES=1\n", 2, "fapu line: expected IRISD0="),
    (f"{MAGIC} 1\nfapu IRISD0=a\n", 2, "'IRISD0=a' is not a number"),
    ("# only a comment\n", 1, "empty file"),
])
def test_own_file_error_paths(text, line, match):
    with pytest.raises(DecodeError, match=match) as e:
        decode_feature_points(text.encode(), source="face.fpt")
    assert e.value.source == "face.fpt" and e.value.line == line


def test_read_fdp_detects_content_and_refuses_other_files():
    assert read_fdp(f"{MAGIC} 1\n2.1 1 2 3\n".encode()).points["2.1"].tolist() == [1, 2, 3]
    with pytest.raises(DecodeError, match=r"<bytes>, line 1: neither an Xface .fdp XML file"):
        read_fdp(b"1.0 candide3.fdp 0 0 0 0 0 0\n")
    with pytest.raises(DecodeError, match=r"line 1: neither"):
        read_fdp(DATA.parent / "fap_text" / "canonical.fap")


def test_file_object_and_text_stream():
    raw = (DATA / "face.fpt").read_bytes()
    a = silent(read_fdp, io.BytesIO(raw))
    b = silent(read_fdp, io.StringIO(raw.decode()))
    assert a.vertex_indices == b.vertex_indices and a.fapu == b.fapu


def test_mesh_names_that_cannot_be_written():
    s = FeaturePointSet.from_points({"2.1": (0, 0, 0)}, meshes={"2.1": "my mesh"})
    with pytest.raises(FaceModelError, match="blanks or '#'"):
        encode_feature_points(s)


def test_own_file_bad_fixture():
    with pytest.raises(DecodeError, match=r"face_bad.fpt, line 2: feature point 2.1: expected 3 "
                                          r"coordinates x y z \(model units\), got '0 -95'"):
        read_fdp(DATA / "face_bad.fpt")


def test_own_file_tolerates_bom_crlf_tabs_and_trailing_comments():
    text = f"\ufeff{MAGIC} 1\r\n2.1\t0\t-95\t10  # chin\r\n\r\n# done\r\n"
    s = silent(read_fdp, text.encode("utf-8"))
    assert s.points["2.1"].tolist() == [0, -95, 10]


def test_own_file_not_utf8():
    with pytest.raises(DecodeError, match=r"line 2: not UTF-8 text \(byte 0xff at offset 30\)"):
        read_fdp(f"{MAGIC} 1\n2.1 0 \xff 0\n".encode("latin-1"))


def test_damaged_files_give_a_set_or_a_decode_error():
    """Seeded random damage to every fixture: never a bare exception."""
    import random
    rng = random.Random(11)
    files = [p.read_bytes() for p in sorted(DATA.iterdir())]
    alphabet = list(b"01 -+.\n\t#9eE<>/=\"'x\x00\xff&;")
    for _ in range(400):
        raw = bytearray(rng.choice(files))
        for _ in range(rng.randint(1, 5)):
            op, pos, byte = rng.choice("sdi"), rng.randrange(len(raw)), rng.choice(alphabet)
            if op == "s":
                raw[pos] = byte
            elif op == "d":
                del raw[pos]
            else:
                raw.insert(pos, byte)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FormatWarning)
            try:
                s = read_fdp(bytes(raw))
            except DecodeError as exc:
                assert exc.source == "<bytes>"
                continue
        assert isinstance(s, FeaturePointSet)


# ------------------------------------------------------------------- XML hardening (issue 12)

_BODY = '<xfdp><fdp name="2.1" index="3"/></xfdp>'


def _decl(encoding):
    return f'<?xml version="1.0" encoding="{encoding}"?>'


@pytest.mark.parametrize("dtd", [
    '<!DOCTYPE xfdp>',
    '<!DOCTYPE xfdp [<!ENTITY a "' + "x" * 290 + '">]>',
    '<!DOCTYPE xfdp SYSTEM "http://example.invalid/x.dtd">',
    '<!DOCTYPE xfdp [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]>',
])
def test_xface_dtds_and_entities_are_refused(dtd, tmp_path):
    path = tmp_path / "bomb.fdp"
    refs = "&a;" * 1000 if "ENTITY a" in dtd else ""
    path.write_text('<?xml version="1.0"?>' + dtd + "<xfdp>" + refs + "</xfdp>")
    with pytest.raises(DecodeError, match=r"bomb.fdp, line 1: a DTD \(<!DOCTYPE ...>\) is not "
                                          r"allowed in an .fdp file") as e:
        read_fdp(path)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("encoding", ["utf-7", "utf-32", "shift_jis", "euc-jp", "gb18030", "big5",
                                      "utf-16-le", "utf-16", "utf-16-be", "iso-8859-1"])
def test_xface_declared_encodings_are_read(encoding):
    s = read_fdp((_decl(encoding) + _BODY).encode(encoding))
    assert s.vertex_indices == {"2.1": 3}


@pytest.mark.parametrize("bom, codec", [(b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be"),
                                        (b"\xef\xbb\xbf", "utf-8")])
def test_xface_with_a_byte_order_mark_is_read(bom, codec, tmp_path):
    path = tmp_path / "bom.fdp"
    path.write_bytes(bom + (_decl(codec.split("-l")[0].split("-b")[0].upper()) + _BODY)
                     .encode(codec))
    assert read_fdp(path).vertex_indices == {"2.1": 3}
    from fapkit.io.fdp import _sniff_xface
    assert _sniff_xface(path.read_bytes())


@pytest.mark.parametrize("data, match", [
    ((_decl("shift_jis") + "\n" + _BODY).encode("ascii") + b"\x81",
     r"line 2: not valid shift_jis text: byte 0x81 at offset 83"),
    (b"\xff\xfe" + (_decl("shift_jis") + _BODY).encode("utf-16-le"),
     r"line 1: the XML declares encoding 'shift_jis' but the file is written in UTF-16-LE"),
    ((_decl("utf-32") + _BODY).encode("ascii"), r"line 1: not valid utf-32"),
])
def test_xface_encoding_errors_are_one_line(data, match):
    with pytest.raises(DecodeError, match=match) as e:
        read_fdp(data)
    assert "\n" not in str(e.value)
