"""Viseme curves as CSV (fapkit.io.visemes_csv)."""
import numpy as np
import pytest

import fapkit
from fapkit.errors import DecodeError
from fapkit.io import _mouth, registry
from fapkit.io.visemes_csv import HEADER, decode_visemes_csv, encode_visemes_csv

from mouth_helpers import random_visemes

# Hand-annotated: 30 fps (from the times); frame 0 pure sil, frame 1 aa 2/3 + oh 1/3 (select1
# aa, blend 42), frame 2 does not send FAP 1, frame 3 pure ou.
CANONICAL = (HEADER + "\n"
             "0,0.0,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"
             "1,0.03333333333333333,0,0,0,0,0,0,0,0,0,0,0.666667,0,0,0.333333,0\n"
             "2,0.06666666666666667,,,,,,,,,,,,,,,\n"
             "3,0.1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,1\n").encode()


def test_canonical_file_reads_as_annotated_and_writes_back_byte_identical(tmp_path):
    seq = decode_visemes_csv(CANONICAL)
    assert seq.fps == 30 and seq.frame_numbers.tolist() == [0, 1, 2, 3]
    assert seq.mask[:, 0].tolist() == [True, True, False, True]
    assert seq.viseme[:, :3].tolist() == [[0, 0, 63], [10, 13, 42], [0, 0, 0], [14, 14, 63]]
    p = tmp_path / "talk.csv"
    p.write_bytes(CANONICAL)
    fapkit.write(fapkit.read(p), tmp_path / "back.csv", format="visemes-csv")
    assert (tmp_path / "back.csv").read_bytes() == CANONICAL


@pytest.mark.parametrize("fps", [24.0, 25.0, 30000 / 1001, 60.0, 12.5])
def test_round_trip_keeps_the_frame_rate_and_the_visemes(fps):
    seq = random_visemes(120, seed=9, fps=fps)
    back = decode_visemes_csv(encode_visemes_csv(seq))
    assert back.fps == fps
    assert np.array_equal(back.viseme, _mouth.canonical_viseme_fields(seq.viseme))


def test_a_single_frame_at_zero_takes_the_given_rate():
    data = (HEADER + "\n0,0.0,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n").encode()
    assert decode_visemes_csv(data).fps == 25 and decode_visemes_csv(data, fps=50).fps == 50


def test_content_detection():
    assert registry.detect_format(CANONICAL, "x.txt").name == "visemes-csv"
    assert not registry.get_format("fap-csv").sniff(CANONICAL)


@pytest.mark.parametrize("body, message", [
    ("", r"v.csv: expected the header 'frame,time,sil,"),
    ("frame,time,a\n", r"v.csv, line 1: expected the header"),
    (HEADER + "\n0,0.0,1\n", r"v.csv, line 2: expected 17 comma-separated cells, got 3"),
    (HEADER + "\nzero,0.0" + ",0" * 15 + "\n", r"v.csv, line 2: expected a frame number, got 'zero'"),
    (HEADER + "\n0,now" + ",0" * 15 + "\n", r"v.csv, line 2: expected a time in seconds, got 'now'"),
    (HEADER + "\n0,0.0,1" + "," * 14 + "\n", r"v.csv, line 2: expected all 15 weights or none"),
    (HEADER + "\n0,0.0,x" + ",0" * 14 + "\n", r"v.csv, line 2: expected a viseme weight, got 'x'"),
    (HEADER + "\n0,0.0" + ",0" * 15 + "\n", r"v.csv, line 2: expected viseme weights >= 0 with at least one above 0"),
    (HEADER + "\n1,0.1,1" + ",0" * 14 + "\n1,0.1,1" + ",0" * 14 + "\n",
     r"v.csv, line 3: expected increasing frame numbers, got 1 after 1"),
    (HEADER + "\n1,0.1,1" + ",0" * 14 + "\n2,0.9,1" + ",0" * 14 + "\n",
     r"v.csv, line 2: time 0.1 s is not the time of frame 1 at 2.22222 fps"),
])
def test_error_paths(body, message):
    with pytest.raises(DecodeError, match=message):
        decode_visemes_csv(body.encode(), "v.csv")


def test_info(tmp_path, capsys):
    from fapkit.cli.main import main
    p = tmp_path / "talk.csv"
    p.write_bytes(CANONICAL)
    assert main(["info", str(p)]) == 0
    assert "visemes-csv, 4 frames at 30 fps" in capsys.readouterr().out
