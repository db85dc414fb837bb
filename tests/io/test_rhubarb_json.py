"""Rhubarb JSON mouth cues (fapkit.io.rhubarb_json)."""
import json

import pytest

import fapkit
from fapkit.errors import DecodeError
from fapkit.io import registry
from fapkit.io.rhubarb_json import decode_rhubarb_json, encode_rhubarb_json

from mouth_helpers import random_visemes

# Hand-annotated: at 30 fps X frames 0-2, A (PP = 1) 3-5, C (E = 11) 6-9 (0.33 s -> frame 10),
# B (SS = 7) 10-14, X 15-17 (0.60 s -> 18 frames); soundFile becomes the stream's name.
CANONICAL = b"""{
  "metadata": {
    "soundFile": "talk.wav",
    "duration": 0.60
  },
  "mouthCues": [
    { "start": 0.00, "end": 0.10, "value": "X" },
    { "start": 0.10, "end": 0.20, "value": "A" },
    { "start": 0.20, "end": 0.33, "value": "C" },
    { "start": 0.33, "end": 0.50, "value": "B" },
    { "start": 0.50, "end": 0.60, "value": "X" }
  ]
}
"""


def test_canonical_file_reads_as_annotated_and_writes_back_byte_identical(tmp_path):
    seq = decode_rhubarb_json(CANONICAL)
    assert seq.fps == 30 and len(seq) == 18 and seq.name == "talk.wav"
    assert seq.viseme[:, 0].tolist() == [0] * 3 + [1] * 3 + [11] * 4 + [7] * 5 + [0] * 3
    p = tmp_path / "talk.json"
    p.write_bytes(CANONICAL)
    fapkit.write(fapkit.read(p), tmp_path / "back.json", format="rhubarb-json")
    assert (tmp_path / "back.json").read_bytes() == CANONICAL


def test_round_trip_keeps_every_frame_and_the_length():
    seq = random_visemes(150)
    back = decode_rhubarb_json(encode_rhubarb_json(seq))
    assert len(back) == len(seq)
    assert encode_rhubarb_json(back) == encode_rhubarb_json(seq)
    doc = json.loads(encode_rhubarb_json(seq, sound_file="a.wav"))
    assert doc["metadata"] == {"soundFile": "a.wav", "duration": 5.0}
    assert all(a["end"] == b["start"] for a, b in zip(doc["mouthCues"], doc["mouthCues"][1:]))


def test_content_detection():
    assert registry.detect_format(CANONICAL, "cues.txt").name == "rhubarb-json"
    assert registry.detect_format(b'{"mouthCues": []}', "").name == "rhubarb-json"


@pytest.mark.parametrize("data, message", [
    (b'{"mouthCues": [', r"r.json, line 1: not JSON: Expecting value"),
    (b'{"metadata": {}}', r'r.json: expected an object with a "mouthCues" list'),
    (b'{"mouthCues": [{"start": 0, "value": "X"}]}', r'r.json: mouthCues\[0\]: expected \{"start", "end", "value"\}'),
    (b'{"mouthCues": [{"start": 0.5, "end": 0.1, "value": "X"}]}', r"r.json: mouthCues\[0\]: expected 0 <= start <= end"),
    (b'{"mouthCues": [{"start": 0, "end": 0.1, "value": "Z"}]}', r"r.json: mouthCues\[0\]: unknown mouth shape 'Z'"),
    (b'{"mouthCues": [{"start": 0.2, "end": 0.3, "value": "X"}, {"start": 0, "end": 0.1, "value": "A"}]}',
     r"r.json: mouthCues\[1\]: the cue starts before the one above it"),
])
def test_error_paths(data, message):
    with pytest.raises(DecodeError, match=message):
        decode_rhubarb_json(data, "r.json")


def test_info(tmp_path, capsys):
    from fapkit.cli.main import main
    p = tmp_path / "talk.json"
    p.write_bytes(CANONICAL)
    assert main(["info", str(p)]) == 0
    assert "rhubarb-json, 18 frames at 30 fps" in capsys.readouterr().out
