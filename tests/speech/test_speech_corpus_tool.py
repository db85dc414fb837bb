"""tools/make_speech_corpus.py: the split rule, espeak-ng phone labels, reusing a corpus."""
import json
import multiprocessing
import shutil
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from fapkit.speech import corpus, visemes

TOOLS = Path(__file__).resolve().parents[2] / "tools"
sys.path.insert(0, str(TOOLS))
import make_speech_corpus as msc  # noqa: E402

SAMPLE = resources.files("fapkit") / "data" / "sample.wav"
PHONES = resources.files("fapkit") / "data" / "sample_phones.txt"


def test_split_rule_test_val_train():
    splits = [msc.split_of(i) for i in range(21)]
    assert [i for i, s in enumerate(splits) if s == "test"] == [0, 7, 14]
    assert [i for i, s in enumerate(splits) if s == "val"] == [3, 10, 17]
    assert splits.count("train") == 15


def _same(segs, want):
    assert [p for *_, p in segs] == [p for *_, p in want]
    assert np.allclose([s[:2] for s in segs], [w[:2] for w in want], atol=1e-12)


def test_espeak_phones_tile_the_audio_and_map_to_known_phones():
    # 1000 samples at 1 kHz: lead-in, "h @ l oU", a comma pause, "w", end pause markers
    events = [(100, "h"), (200, "@"), (300, "l"), (400, "oU"), (600, "_:"), (700, "_"),
              (700, "w"), (900, "_:"), (1000, "_")]
    segs = msc.espeak_phones(events, 1000, 1000, "en-us+m3", offset_s=0.3, total_s=1.6)
    _same(segs, [(0.0, 0.4, "pau"), (0.4, 0.5, "hh"), (0.5, 0.6, "ax"), (0.6, 0.7, "l"),
                 (0.7, 0.9, "ow"), (0.9, 1.0, "pau"), (1.0, 1.2, "w"), (1.2, 1.6, "pau")])
    assert all(a[1] == b[0] for a, b in zip(segs, segs[1:]))
    visemes.phones_to_visemes(segs)          # every phone has a viseme


def test_espeak_phones_language_overrides_and_splits():
    ev = [(0, "3"), (100, "A@")]
    assert [p for *_, p in msc.espeak_phones(ev, 200, 1000, "en-gb+f2")] == ["ax", "aa"]
    us = msc.espeak_phones(ev, 200, 1000, "en-us+m3")
    _same(us, [(0.0, 0.1, "axr"), (0.1, 0.15, "aa"), (0.15, 0.2, "r")])
    assert [p for *_, p in msc.espeak_phones([(0, "oU")], 100, 1000, "en-gb-scotland+m1")] == ["ao"]


def test_every_espeak_mapping_has_a_viseme():
    table = dict(msc.ESPEAK_PHONES)
    for over in msc.ESPEAK_PHONES_LANGUAGE.values():
        table.update({f"{k}'": v for k, v in over.items()})
    for v in table.values():
        for ph in (v,) if isinstance(v, str) else v:
            assert ph in visemes.PHONE_VISEMES


def test_unknown_espeak_phoneme_names_the_table():
    with pytest.raises(KeyError, match="'Q!' .* ESPEAK_PHONES"):
        msc.espeak_phones([(0, "Q!")], 100, 1000, "en-us")


def _festival_corpus(d, sentences):
    """Festival-style entries for sentences 0..3 (kal at two stretches, ked held out)."""
    d.mkdir()
    rows = [ln.split() for ln in PHONES.read_text().splitlines() if not ln.startswith("#")]
    phones = [(float(a), float(b), p) for a, b, p in rows]
    x = corpus.load_wav16(SAMPLE)
    entries = []
    for i in range(4):
        for voice, st, split in (("kal", 1.0, "train"), ("kal", 1.25, "train"),
                                 ("ked", 1.0, "heldout_voice")):
            if i == 0 and st != 1.0:
                continue
            uid = f"{voice}_s{int(st * 100)}_{i:04d}"
            shutil.copy(SAMPLE, d / f"{uid}.wav")
            msc.write_segs(d / f"{uid}.segs", phones)
            np.savez(d / f"{uid}.npz", **corpus.targets_for(phones, len(x)))
            entries.append({"id": uid, "voice": voice, "stretch": st, "sentence": i,
                            "text": sentences[i], "split": "test" if i == 0 and voice == "kal"
                            else split, "frames": 0, "rate": 16000})
    (d / "corpus.json").write_text(json.dumps(entries))
    return entries


def test_reuse_festival_relabels_splits_and_leaves_the_source_alone(tmp_path, capsys):
    sentences = ["One.", "Two.", "Three.", "Four."]
    _festival_corpus(tmp_path / "src", sentences)
    before = {p.name: p.read_bytes() for p in (tmp_path / "src").iterdir()}
    out = tmp_path / "out"
    out.mkdir()
    split = [msc.split_of(i) for i in range(4)]
    got = msc.reuse_festival(tmp_path / "src", out, sentences, split, 1.0)
    by = {e["id"]: e["split"] for e in got}
    assert by == {"kal_s100_0000": "test", "kal_s100_0001": "train", "kal_s125_0001": "train",
                  "kal_s100_0002": "train", "kal_s125_0002": "train",
                  "kal_s100_0003": "val",                # its 1.25 copy is dropped
                  "ked_s100_0000": "heldout_voice", "ked_s100_0001": "heldout_voice",
                  "ked_s100_0002": "heldout_voice", "ked_s100_0003": "heldout_voice"}
    for e in got:
        assert (out / f"{e['id']}.npz").exists() and e["frames"] > 0
    # rewriting the targets of the new corpus never writes through a link into the source
    msc.write_targets(out / "kal_s100_0001", {"fap": np.zeros((3, 5), np.float32)})
    assert {p.name: p.read_bytes() for p in (tmp_path / "src").iterdir()} == before
    with pytest.raises(SystemExit, match="speaks 'One.'"):
        msc.reuse_festival(tmp_path / "src", out, ["Other."] * 4, split, 1.0)


def _speak(args):
    voice, text = args
    x, rate, phonemes = msc.espeak_synth(voice, text)
    return x, rate, phonemes


@pytest.mark.skipif(not Path(msc.ESPEAK_LIB).exists(), reason="libespeak-ng not installed")
def test_espeak_library_phoneme_events_match_the_audio():
    with multiprocessing.get_context("fork").Pool(1, maxtasksperchild=1) as pool:
        x, rate, phonemes = pool.map(_speak, [("en-us+m3", "Hello, old sailor.")])[0]
    assert rate == 22050 and x.dtype == np.int16
    segs = msc.espeak_phones(phonemes, len(x), rate, "en-us+m3")
    assert segs[-1][1] == pytest.approx(len(x) / rate)
    assert [p for *_, p in segs if p != "pau"][:4] == ["hh", "ax", "l", "ow"]
    assert sum(p == "pau" for *_, p in segs) >= 2             # the comma and the end
    for a, b, p in segs:
        seg = x[int(round(a * rate)):int(round(b * rate))]
        if p == "pau":
            assert np.abs(seg).max(initial=0) == 0             # espeak-ng pauses are digital zero
        elif b - a > 0.03:
            assert np.abs(seg).max() > 100


def test_espeak_work_held_out_and_val_voices_speak_only_their_sentences():
    sentences = [f"sentence {i}" for i in range(15)]
    split = [msc.split_of(i) for i in range(15)]
    work = msc.espeak_work(sentences, split, ["en-us+m3"], ["en-gb-scotland+m1"], ["en-029+m4"])
    by = {}
    for voice, uid, text, sp in work:
        by.setdefault(voice, []).append((int(uid.rsplit("_", 1)[1]), sp))
        assert text == sentences[int(uid.rsplit("_", 1)[1])]
    assert by["en-us+m3"] == [(i, split[i]) for i in range(15)]
    assert by["en-gb-scotland+m1"] == [(i, "heldout_voice") for i in range(15) if split[i] == "test"]
    assert by["en-029+m4"] == [(i, "val_voice") for i in range(15) if split[i] == "val"]
    assert len({uid for _, uid, _, _ in work}) == len(work)          # ids are unique
