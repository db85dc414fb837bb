"""Rhubarb TSV mouth cues (fapkit.io.rhubarb_tsv)."""

import pytest

import fapkit
from fapkit.errors import DecodeError
from fapkit.io import registry
from fapkit.io.rhubarb_tsv import decode_rhubarb_tsv, encode_rhubarb_tsv

from mouth_helpers import random_visemes

# Hand-annotated: at 30 fps X at frame 0, A (P B M: viseme PP = 1) from 0.10 s = frame 3, C (E = 11)
# from frame 6, B (SS = 7) from 0.33 s = frame 10 (9.9 rounds to 10), rest X at frame 15.
CANONICAL = b"0.00\tX\n0.10\tA\n0.20\tC\n0.33\tB\n0.50\tX\n"


def test_canonical_file_reads_as_annotated_and_writes_back_byte_identical(tmp_path):
    seq = decode_rhubarb_tsv(CANONICAL)
    assert seq.fps == 30 and len(seq) == 16
    assert seq.viseme[:, 0].tolist() == [0] * 3 + [1] * 3 + [11] * 4 + [7] * 5 + [0]
    assert (seq.viseme[:, 1] == seq.viseme[:, 0]).all() and (seq.viseme[:, 2] == 63).all()
    assert seq.mask[:, 0].all() and not seq.mask[:, 1:].any()
    p = tmp_path / "talk.tsv"
    p.write_bytes(CANONICAL)
    fapkit.write(fapkit.read(p), tmp_path / "back.tsv")
    assert (tmp_path / "back.tsv").read_bytes() == CANONICAL


def test_a_stream_not_ending_at_rest_gets_the_final_x_line():
    seq = random_visemes(90)
    data = encode_rhubarb_tsv(seq)
    assert data.endswith(b"3.00\tX\n")
    back = decode_rhubarb_tsv(data)
    # the cue boundaries and every frame come back, plus the one rest frame of the last X
    assert len(back) == 91 and back.viseme[-1, 0] == 0
    assert encode_rhubarb_tsv(back) == data


def test_other_frame_rates_keep_their_frames():
    seq = random_visemes(200)
    seq.fps = 120.0                                   # 2 decimals cannot tell 1/120 s steps apart
    back = decode_rhubarb_tsv(encode_rhubarb_tsv(seq), fps=120)
    assert encode_rhubarb_tsv(back) == encode_rhubarb_tsv(seq)


def test_content_detection():
    assert registry.detect_format(CANONICAL, "no_extension").name == "rhubarb-tsv"
    assert registry.detect_format(b"\n0\tX\n", "").name == "rhubarb-tsv"
    assert not registry.get_format("rhubarb-tsv").sniff(b"0.00 X\n")


@pytest.mark.parametrize("data, message", [
    (b"0.00\tX\n0.10 A\n", r"t.tsv, line 2: expected 'start<TAB>shape', got '0.10 A'"),
    (b"0.00\tX\nsoon\tA\n", r"t.tsv, line 2: expected a start time in seconds, got 'soon'"),
    (b"0.00\tX\n-1\tA\n", r"t.tsv, line 2: expected a start time >= 0 s, got '-1'"),
    (b"0.00\tX\n0.10\tQ\n", r"t.tsv, line 2: unknown mouth shape 'Q', expected one of A, B, C, D, E, F, G, H, X"),
    (b"0.50\tX\n0.10\tA\n", r"t.tsv, line 2: cue starts before the one above it \(frame 3 < 15\)"),
    (b"\n\n", r"t.tsv: no cues"),
    (b"0.00\tX\n\xff\tA\n", r"t.tsv, line 2: not UTF-8 text"),
])
def test_error_paths(data, message):
    with pytest.raises(DecodeError, match=message):
        decode_rhubarb_tsv(data, "t.tsv")


def test_bad_frame_rate():
    with pytest.raises(DecodeError, match="t.tsv: the frame rate must be > 0, got 0"):
        decode_rhubarb_tsv(CANONICAL, "t.tsv", fps=0)


def test_info(tmp_path, capsys):
    from fapkit.cli.main import main
    p = tmp_path / "talk.tsv"
    p.write_bytes(CANONICAL)
    assert main(["info", str(p)]) == 0
    assert "rhubarb-tsv, 16 frames at 30 fps" in capsys.readouterr().out


def test_reading_cues_loads_neither_the_bitstream_codec_nor_numba(tmp_path):
    # the cue and curve formats are detected before the bitstream codec (registry._BUILTIN)
    import json
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    p = tmp_path / "talk.tsv"
    p.write_bytes(CANONICAL)
    code = (f"import fapkit, sys, json\nfapkit.read({str(p)!r})\n"
            "print(json.dumps([m for m in ('numba', 'fapkit.io.fba') if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=root, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
