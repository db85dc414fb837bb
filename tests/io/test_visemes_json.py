"""Viseme curves as JSON (fapkit.io.visemes_json)."""
import json

import numpy as np
import pytest

import fapkit
from fapkit.errors import DecodeError
from fapkit.io import _mouth, registry
from fapkit.io.visemes_json import decode_visemes_json, encode_visemes_json

from mouth_helpers import random_visemes

# Hand-annotated: frame 0 pure sil; frame 1 aa 2/3 and oh 1/3 (select1 aa, blend 42); frame 2
# does not send FAP 1; frame 4 pure PP.
CANONICAL = b"""{
  "format": "mpeg4-visemes",
  "name": "talk",
  "fps": 25,
  "visemes": ["sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou"],
  "frames": [0, 1, 2, 4],
  "weights": [
    [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.666667, 0, 0, 0.333333, 0],
    null,
    [0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  ]
}
"""


def test_canonical_file_reads_as_annotated_and_writes_back_byte_identical(tmp_path):
    seq = decode_visemes_json(CANONICAL)
    assert seq.fps == 25 and seq.name == "talk" and seq.frame_numbers.tolist() == [0, 1, 2, 4]
    assert seq.mask[:, 0].tolist() == [True, True, False, True]
    assert seq.viseme[:, :3].tolist() == [[0, 0, 63], [10, 13, 42], [0, 0, 0], [1, 1, 63]]
    p = tmp_path / "talk.visemes.json"
    p.write_bytes(CANONICAL)
    fapkit.write(fapkit.read(p), tmp_path / "back.visemes.json")
    assert (tmp_path / "back.visemes.json").read_bytes() == CANONICAL


def test_round_trip_weights_exact_and_fields_canonical():
    seq = random_visemes(300, seed=5)
    seq.viseme[:, 2] = np.random.default_rng(2).integers(0, 64, len(seq))
    back = decode_visemes_json(encode_visemes_json(seq))
    assert np.array_equal(back.viseme, _mouth.canonical_viseme_fields(seq.viseme))
    assert np.allclose(_mouth.viseme_weights(back), _mouth.viseme_weights(seq), atol=1e-6)
    assert encode_visemes_json(back) == encode_visemes_json(seq)
    assert json.loads(encode_visemes_json(seq))["fps"] == 30


def test_empty_stream():
    seq = fapkit.FapSequence.empty(30)
    assert len(decode_visemes_json(encode_visemes_json(seq))) == 0


def test_content_detection():
    assert registry.detect_format(CANONICAL, "x.json").name == "visemes-json"
    assert not registry.get_format("rhubarb-json").sniff(CANONICAL)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format="other"), r'v.json: expected an object with "format": "mpeg4-visemes"'),
    (lambda d: d.update(fps=0), r'v.json: expected "fps" > 0, got 0'),
    (lambda d: d.update(visemes=d["visemes"][:3]), r'v.json: expected "visemes": \[.sil.'),
    (lambda d: d.update(frames=[0, 1]), r'v.json: expected "frames" and "weights" lists of the same length'),
    (lambda d: d.update(frames=[0, 2, 1, 4]), r'v.json: expected "frames": increasing integers'),
    (lambda d: d["weights"].__setitem__(1, [1, 2]), r"v.json: weights\[1\]: expected 15 numbers or null"),
    (lambda d: d["weights"].__setitem__(3, [0] * 15), r"v.json: weights\[3\]: expected weights >= 0 with at least one above 0"),
])
def test_error_paths(edit, message):
    doc = json.loads(CANONICAL)
    edit(doc)
    with pytest.raises(DecodeError, match=message):
        decode_visemes_json(json.dumps(doc).encode(), "v.json")


def test_not_json_names_the_line():
    with pytest.raises(DecodeError, match=r"v.json, line 3: not JSON"):
        decode_visemes_json(b'{"format": "mpeg4-visemes",\n"fps": 25,\n}', "v.json")


def test_info(tmp_path, capsys):
    from fapkit.cli.main import main
    p = tmp_path / "talk.visemes.json"
    p.write_bytes(CANONICAL)
    assert main(["info", str(p)]) == 0
    assert "visemes-json, 4 frames at 25 fps" in capsys.readouterr().out
