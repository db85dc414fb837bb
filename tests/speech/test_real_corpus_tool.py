"""tools/make_real_corpus.py: the drascula.dat table format, clip matching, the alignment check."""
import struct
import sys
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parents[2] / "tools"
sys.path.insert(0, str(TOOLS))
import make_real_corpus as mrc  # noqa: E402


def _entry(text: str) -> bytes:
    body = text.encode("latin-1") + b"\0"
    body += b"\0" * (-(len(body) + 4) % 4)
    return struct.pack(">I", 4 + len(body)) + body


def _table(langs) -> bytes:
    """A text table as the module doc describes it: u16 count, per language u16 size,
    entries, u16 0."""
    out = struct.pack(">H", len(langs[0]))
    for texts in langs:
        body = b"".join(_entry(t) for t in texts)
        out += struct.pack(">H", 2 + len(body)) + body + b"\0\0"
    return out


def test_text_tables_parse_in_order_after_other_bytes():
    hero = [[""] + [f"TEXT {i}" for i in range(1, 120)] for _ in range(6)]
    other = [["HI", "HELLO THERE, MY FRIEND", "NO"] for _ in range(6)]
    data = b"DRASCULA\x00\x06" + bytes(range(40)) + _table(hero) + _table(other) + b"\x12\x34"
    tables = mrc.read_text_tables(data)
    assert len(tables) == 2
    assert tables[0][0][:3] == ["", "TEXT 1", "TEXT 2"] and len(tables[0][0]) == 120
    assert tables[1][5] == ["HI", "HELLO THERE, MY FRIEND", "NO"]


def test_parse_table_rejects_bytes_that_are_not_a_table():
    good = _table([["A", "BB"] for _ in range(6)])
    assert mrc.parse_table(good, 0) is not None
    bad = bytearray(good)
    bad[4:8] = struct.pack(">I", 6)          # an entry length that is not a multiple of 4
    assert mrc.parse_table(bytes(bad), 0) is None
    assert mrc.parse_table(good[:-2], 0) is None     # the last language's trailing u16 0 missing


def test_match_prefixes_picks_the_table_whose_text_lengths_follow_the_durations():
    rng = np.random.default_rng(0)
    lengths = rng.integers(5, 80, 30)
    right = ["x" * int(n) for n in lengths]
    wrong = ["x" * int(n) for n in rng.permutation(lengths)]
    durations = {"VB": {n: 0.07 * len(right[n]) + rng.normal(0, 0.2) for n in range(1, 30)},
                 "F": {1: 1.0, 2: 2.0, 3: 3.0}}
    m = mrc.match_prefixes(durations, [wrong, right])
    assert set(m) == {"VB"}                  # F: too few clips to match
    assert m["VB"][0] == 1 and m["VB"][1] > 0.9


def test_transcript_words_and_splits():
    assert mrc.transcript_words("WHAT SHOULD I DO, SHOULD I PULL IT OFF?") == \
        "what should i do should i pull it off"
    assert mrc.transcript_words("I HAVEN'T OPENED IT") == "i haven't opened it"
    assert mrc.transcript_words("TRANSILVANIA, 1993") is None
    assert mrc.split_of("VB", 10) == "heldout_voice"
    assert [mrc.split_of("", n) for n in (10, 15, 11)] == ["test", "val", "train"]


def test_read_als_skips_the_header_and_centres_unsigned_bytes(tmp_path):
    p = tmp_path / "1.ALS"
    p.write_bytes(b"\x80" * mrc.ALS_HEADER + bytes([128, 255, 0, 64]))
    assert np.allclose(mrc.read_als(p), [0.0, 127 / 128, -1.0, -0.5])


def _speechy(seconds, spans, rate=16000):
    """Noise bursts of 0.3 amplitude over ``spans`` [(a, b)] s, digital silence elsewhere."""
    x = np.zeros(int(seconds * rate))
    rng = np.random.default_rng(1)
    for a, b in spans:
        x[int(a * rate):int(b * rate)] = 0.3 * rng.standard_normal(int(b * rate) - int(a * rate))
    return x


def _phones(a, b, n):
    step = (b - a) / n
    return [(a + i * step, a + (i + 1) * step, "aa") for i in range(n)]


def test_alignment_check_accepts_a_good_alignment_and_names_the_wrong_ones():
    x = _speechy(3.0, [(0.5, 1.5), (2.0, 2.5)])
    good = [(0.0, 0.5, "pau")] + _phones(0.5, 1.5, 10) + [(1.5, 2.0, "pau")] + \
        _phones(2.0, 2.5, 5) + [(2.5, 3.0, "pau")]
    assert mrc.alignment_problems(x, good) == []
    assert mrc.alignment_problems(x, []) == ["alignment failed"]
    # the words squeezed into the first burst: the second burst sits under a pause label
    short = [(0.0, 0.5, "pau")] + _phones(0.5, 1.5, 15) + [(1.5, 3.0, "pau")]
    assert [p.split(" (")[0] for p in mrc.alignment_problems(x, short)] == \
        ["speech under pause labels"]
    # phones spread over the silence between the bursts
    spread = [(0.0, 0.5, "pau")] + _phones(0.5, 3.0, 25)
    assert [p.split(" (")[0] for p in mrc.alignment_problems(x, spread)] == \
        ["silence under phones"]
    squeezed = [(0.0, 0.5, "pau")] + _phones(0.5, 1.1, 20) + _phones(1.1, 1.5, 2) + \
        [(1.5, 2.0, "pau")] + _phones(2.0, 2.5, 5) + [(2.5, 3.0, "pau")]
    assert [p.split(" (")[0] for p in mrc.alignment_problems(x, squeezed)] == \
        ["squeezed alignment"]
