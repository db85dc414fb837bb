"""The format registry: detection by content then extension, atomic writes, file objects."""
import io
import os

import numpy as np
import pytest

import fapkit
from fapkit.errors import UnknownFormatError
from fapkit.io import registry


@pytest.fixture
def toy_format():
    """A throwaway format: magic b'TOY\\n', then the frame count."""
    def sniff(head):
        return head.startswith(b"TOY\n")

    def reader(f, source="", **kw):
        n = int(f.read().split(b"\n")[1])
        return fapkit.FapSequence.from_tracks({"open_jaw": np.arange(n)}, fps=25, name=source)

    def writer(seq, f, fail=False, **kw):
        f.write(b"TOY\n")
        if fail:
            raise RuntimeError("writer failed half-way")
        f.write(str(len(seq)).encode())

    fmt = registry.Format("toy", (".toy",), sniff, reader, writer, "test format")
    registry.register_format(fmt)
    yield fmt
    registry._FORMATS.pop("toy", None)


def test_read_by_content_even_with_wrong_extension(tmp_path, toy_format):
    p = tmp_path / "looks_like.txt"
    p.write_bytes(b"TOY\n3")
    assert len(fapkit.read(p)) == 3
    assert len(fapkit.read(io.BytesIO(b"TOY\n4"))) == 4
    assert len(fapkit.read(b"TOY\n5")) == 5


def test_write_picks_format_by_extension_and_is_atomic(tmp_path, toy_format):
    seq = fapkit.FapSequence.from_tracks({"open_jaw": [1, 2]}, fps=25)
    out = tmp_path / "a.toy"
    fapkit.write(seq, out)
    assert out.read_bytes() == b"TOY\n2"
    with pytest.raises(RuntimeError, match="half-way"):
        fapkit.write(seq, out, fail=True)
    assert out.read_bytes() == b"TOY\n2"                 # the old file is untouched
    assert os.listdir(tmp_path) == ["a.toy"]             # and no temporary file is left
    buf = io.BytesIO()
    fapkit.write(seq, buf, format="toy")
    assert buf.getvalue() == b"TOY\n2"


def test_unknown_formats_are_clear(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"\x00\x01garbage")
    with pytest.raises(UnknownFormatError, match="not a FAP stream fapkit can read"):
        fapkit.read(p)
    with pytest.raises(UnknownFormatError, match="cannot tell the output format"):
        fapkit.write(fapkit.FapSequence.empty(), tmp_path / "x.xyz")
    with pytest.raises(UnknownFormatError, match="unknown format 'nope'"):
        registry.get_format("nope")


def test_written_files_get_ordinary_permissions(tmp_path, toy_format):
    out = tmp_path / "perm.toy"
    fapkit.write(fapkit.FapSequence.from_tracks({"open_jaw": [1]}, fps=25), out)
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o666 & ~umask


def _chunks(n=10, k=3):
    seq = fapkit.FapSequence.from_tracks({"open_jaw": np.arange(n) * 7, "raise_b_midlip": -np.arange(n)},
                                         fps=25, name="talk")
    return seq, [seq[i:i + k] for i in range(0, n, k)]


def test_open_writer_gathers_chunks_for_a_format_without_a_streaming_writer(tmp_path, toy_format):
    seq, chunks = _chunks()
    out = tmp_path / "x.toy"
    with registry.open_writer(out, 25) as w:
        for c in chunks:
            w.write(c)
        assert not out.exists()
    assert out.read_bytes() == b"TOY\n10"
    with pytest.raises(RuntimeError, match="stop"):
        with registry.open_writer(tmp_path / "y.toy", 25) as w:
            w.write(chunks[0])
            raise RuntimeError("stop")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.toy"]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        registry.open_writer(tmp_path / "no" / "z.toy", 25)


def test_open_writer_streams_fap_text_as_the_whole_sequence(tmp_path):
    from fapkit.io.fap_text import encode_fap_text
    seq, chunks = _chunks()
    buf = io.BytesIO()
    with registry.open_writer(buf, 25, "talk", format="fap") as w:
        for c in chunks:
            w.write(c)
    assert buf.getvalue() == encode_fap_text(seq)


def test_open_writer_streams_fba_to_the_frames_written(tmp_path):
    seq, chunks = _chunks()
    out = tmp_path / "x.fba"
    with registry.open_writer(out, 25, fap_quant=0) as w:
        for c in chunks:
            w.write(c)
    back = fapkit.read(out)
    assert np.array_equal(back.values, seq.values) and np.array_equal(back.mask, seq.mask)


def test_open_writer_names_the_file_in_a_refused_argument(tmp_path):
    out = tmp_path / "x.fba"
    with pytest.raises(fapkit.errors.EncodeError, match=r"x\.fba: frame rate 29\.3 cannot be written"):
        registry.open_writer(out, 29.3)
    assert list(tmp_path.iterdir()) == []
