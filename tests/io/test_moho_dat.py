"""Moho switch data (fapkit.io.moho_dat)."""
import pytest

import fapkit
from fapkit.errors import DecodeError
from fapkit.io import registry
from fapkit.io.moho_dat import decode_moho_dat, encode_moho_dat
from fapkit.io.rhubarb_tsv import decode_rhubarb_tsv

from mouth_helpers import random_visemes

# Hand-annotated: the same cues as the TSV fixture, in 1-based frames at 30 fps: X at frame 1
# (stream frame 0), A at 4 (stream frame 3), C at 7, B at 11, rest X at 16.
CANONICAL = b"MohoSwitch1\n1 X\n4 A\n7 C\n11 B\n16 X\n"


def test_canonical_file_reads_as_annotated_and_writes_back_byte_identical(tmp_path):
    seq = decode_moho_dat(CANONICAL)
    assert seq == decode_rhubarb_tsv(b"0.00\tX\n0.10\tA\n0.20\tC\n0.33\tB\n0.50\tX\n")
    p = tmp_path / "talk.dat"
    p.write_bytes(CANONICAL)
    fapkit.write(fapkit.read(p), tmp_path / "back.dat")
    assert (tmp_path / "back.dat").read_bytes() == CANONICAL


def test_round_trip_in_frames_at_any_rate():
    seq = random_visemes(100)
    seq.fps = 24.0
    back = decode_moho_dat(encode_moho_dat(seq), fps=24)
    assert back.fps == 24 and back[:100].viseme[:, 0].tolist() == decode_moho_dat(
        encode_moho_dat(back), fps=24)[:100].viseme[:, 0].tolist()
    assert encode_moho_dat(back) == encode_moho_dat(seq)


def test_content_detection():
    assert registry.detect_format(CANONICAL, "x.txt").name == "moho-dat"


@pytest.mark.parametrize("data, message", [
    (b"MohoSwitch2\n1 X\n", r"m.dat, line 1: expected the header 'MohoSwitch1', got 'MohoSwitch2'"),
    (b"", r"m.dat: expected the header 'MohoSwitch1', got ''"),
    (b"MohoSwitch1\n1 X\n4\n", r"m.dat, line 3: expected 'frame shape', got '4'"),
    (b"MohoSwitch1\n1 X\nfour A\n", r"m.dat, line 3: expected a frame number \(1-based\), got 'four'"),
    (b"MohoSwitch1\n0 X\n", r"m.dat, line 2: expected a frame number >= 1, got 0"),
    (b"MohoSwitch1\n1 X\n4 rest\n", r"m.dat, line 3: unknown mouth shape 'rest'"),
    (b"MohoSwitch1\n\n", r"m.dat: no cues after the header"),
])
def test_error_paths(data, message):
    with pytest.raises(DecodeError, match=message):
        decode_moho_dat(data, "m.dat")


def test_info(tmp_path, capsys):
    from fapkit.cli.main import main
    p = tmp_path / "talk.dat"
    p.write_bytes(CANONICAL)
    assert main(["info", str(p)]) == 0
    assert "moho-dat, 16 frames at 30 fps" in capsys.readouterr().out
