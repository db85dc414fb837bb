"""The phonetic estimator (fapkit/speech/phonetic.py, phones.py, lts.py) with known answers.

Real speech: Debian alsa-utils' /usr/share/sounds/alsa/*.wav (one speaker saying the channel
names, 48 kHz), skipped when absent. No test here judges accuracy; tools/compare_phonetic.py
does, on real corpora.
"""
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from fapkit import spec
from fapkit.errors import AlignmentWarning, AudioWarning, FapkitError, TranscriptError
from fapkit.face import generic_head
from fapkit.speech import lts, phones, phonetic, visemes

pytest.importorskip("pocketsphinx")

ALSA = Path("/usr/share/sounds/alsa")
JAW = spec.fap("open_jaw").index
LIP_COLS = [spec.fap(n).index for n in visemes.LIP_FAPS]


def _alsa(name):
    p = ALSA / f"{name}.wav"
    if not p.exists():
        pytest.skip(f"{p} absent (Debian alsa-utils)")
    import soundfile as sf
    x, rate = sf.read(p, dtype="float32")
    return x, rate


@pytest.fixture(scope="module")
def rec():
    return phones.Recogniser()


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        return fn(*a, **kw)


def _vowelish(seconds, rate=16000, f0=120.0, seed=0):
    """A voiced, vowel-like signal: a glottal pulse train through two formant resonators."""
    from scipy import signal
    n = int(seconds * rate)
    src = np.zeros(n)
    src[::int(rate / f0)] = 1.0
    y = src
    for f, bw in ((700, 110), (1200, 120)):
        r = np.exp(-np.pi * bw / rate)
        y = signal.lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * f / rate), r * r], y)
    y *= np.hanning(n) ** 0.2
    return 0.3 * y / np.abs(y).max()


def _room_noise(seconds, level_db, rate=16000, seed=1):
    """Pink-ish room noise with a 50 Hz hum at ``level_db`` dB full scale (RMS)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    w = np.cumsum(rng.standard_normal(n)) * 0.02 + rng.standard_normal(n)
    w += 0.5 * np.sin(2 * np.pi * 50 * np.arange(n) / rate) * w.std()
    w -= w.mean()
    return w / np.sqrt(np.mean(w ** 2)) * 10 ** (level_db / 20)


# ---------------------------------------------------------------------- known answers
def test_a_pause_of_room_noise_gives_neutral_frames(rec):
    rate = 16000
    noise = _room_noise(5.0, -50.0)
    x = noise.copy()
    x[:int(1.5 * rate)] += _vowelish(1.5)
    x[int(3.5 * rate):] += _vowelish(1.5)
    seq = phonetic.phonetic_to_fap(x, rate, recogniser=rec)
    t = (np.arange(len(seq.values)) + 0.5) / seq.fps
    pause = (t > 1.75) & (t < 3.25)                 # the noise-only stretch, 250 ms margins
    assert pause.sum() > 40
    assert not seq.values[pause].any()              # every FAP neutral
    assert (seq.viseme[pause, 0] == visemes.viseme_number("sil")).all()
    assert seq.values[~pause, JAW].max() > 0        # while the voiced parts move the jaw


def test_digital_silence_and_short_input():
    seq = phonetic.phonetic_to_fap(np.zeros(16000), 16000)
    assert len(seq.values) == 30 and not seq.values.any()
    with pytest.raises(FapkitError, match="shorter than one block"):
        phonetic.phonetic_to_fap(np.zeros(100), 16000)


def test_a_known_m_closes_the_lips_on_the_generic_head():
    # /m/ between two open vowels: the jaw is still open from them at the /m/'s centre
    segs = [(0.0, 0.2, "sil"), (0.2, 0.45, "aa"), (0.45, 0.52, "m"), (0.52, 0.8, "aa"),
            (0.8, 1.0, "sil")]
    seq = phonetic.segments_to_fap(segs, 16000, 30.0)
    h = generic_head()
    gap = []
    for row in seq.values:
        v = h.deform(row.astype(np.float64))
        gap.append(np.linalg.norm(v[h.fp_vertex["2.2"]] - v[h.fp_vertex["2.3"]]))
    gap = np.array(gap)
    i = int(0.485 * 30)
    assert seq.values[i, JAW] > 50
    assert gap[i] <= 0.2 * np.percentile(gap, 95)        # the closure measure
    assert seq.viseme[i, 0] == visemes.viseme_number("PP")


def test_real_f_brings_the_lower_lip_to_the_upper_teeth(rec):
    x, rate = _alsa("Front_Center")
    segs = _quiet(phonetic.phone_segments, x, rate, text="front center", recogniser=rec)
    f = next(s for s in segs if s[2] == "f")
    seq = _quiet(phonetic.phonetic_to_fap, x, rate, text="front center", recogniser=rec)
    i = int(0.5 * (f[0] + f[1]) * seq.fps)
    h = generic_head()
    v = h.deform(seq.values[i].astype(np.float64))
    teeth = h.feature_points["9.10"]
    assert (np.linalg.norm(v[h.fp_vertex["2.3"]] - teeth)
            < 0.5 * np.linalg.norm(h.feature_points["2.3"] - teeth))
    assert seq.values[i, spec.fap("push_b_lip").index] < 0        # drawn back to the teeth


def test_recognition_of_real_speech_any_rate_and_channels(rec):
    x, rate = _alsa("Side_Right")                   # "side right", 48 kHz mono
    segs = _quiet(phonetic.phone_segments, x, rate, recogniser=rec)
    heard = [p for *_, p in segs]
    assert heard[0] == "sil" and heard[-1] == "sil"
    assert {"s", "r", "t"} <= set(heard)
    assert all(p in visemes.PHONE_VISEMES for p in heard)
    stereo = np.stack([x, x], axis=1)
    with pytest.warns(AudioWarning, match="mixed down"):
        a = _quiet_stereo(stereo, rate, rec)
    b = _quiet(phonetic.phonetic_to_fap, x, rate, recogniser=rec)
    assert np.array_equal(a.values, b.values)


def _quiet_stereo(x, rate, rec):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "resampled", AudioWarning)
        return phonetic.phonetic_to_fap(x, rate, recogniser=rec)


# ---------------------------------------------------------------------- transcripts
def test_transcript_alignment_with_an_out_of_dictionary_word(rec):
    x, rate = _alsa("Front_Center")
    assert rec.aligner.lookup_word("sentter") is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", AlignmentWarning)
        segs = _quiet(phonetic.phone_segments, x, rate, text="Front sentter!", recogniser=rec)
    speech = [p for *_, p in segs if p != "sil"]
    assert speech == ["f", "r", "ah", "n", "t"] + lts.spell("sentter")
    assert lts.spell("sentter") == ["s", "eh", "n", "t", "er"]


def test_a_failing_alignment_warns_with_the_span_and_what_was_heard(rec):
    x, rate = _alsa("Rear_Left")
    with pytest.warns(AlignmentWarning, match=r"from 0\.00 s to 1\.3\d s .*recognition heard") as w:
        segs = _quiet(phonetic.phone_segments, x, rate, text="banana pudding", recogniser=rec)
    assert len(w) == 1
    assert "l" in [p for *_, p in segs]             # recognition's phones are used there


def test_long_transcript_is_aligned_stretch_by_stretch(rec):
    parts = [_alsa(n) for n in ("Front_Left", "Rear_Right", "Side_Left", "Front_Right")]
    rate = parts[0][1]
    gap = np.zeros(int(0.6 * rate), np.float32)
    x = np.concatenate([np.concatenate([p[0], gap]) for p in parts] * 2)
    text = " ".join(["front left rear right side left front right"] * 2)
    old = phonetic.ALIGN_WHOLE_S
    phonetic.ALIGN_WHOLE_S = 5.0                    # force the stretch-by-stretch path
    try:
        est = phonetic.PhoneticToFap(text=text, recogniser=rec, max_stretch_s=5.0,
                                     total_s=len(x) / rate)
        est.collect = []
        x16 = _quiet(phonetic._prepare, x, rate, "test")
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            est.feed_arrays(x16)
            est.flush_arrays()
    finally:
        phonetic.ALIGN_WHOLE_S = old
    assert est.aligner.pos == len(phones.transcript_words(text))     # every word used
    fails = [k for k in w if issubclass(k.category, AlignmentWarning)]
    assert len(fails) <= 1
    speech = [p for *_, p in est.collect if p != "sil"]
    assert speech.count("f") >= 5                    # front x4, left x4 (one stretch may fall back)


# ---------------------------------------------------------------------- long files, memory
class _Spy(phones.Recogniser):
    def __init__(self):
        super().__init__()
        self.lengths = []

    def phones(self, pcm16, offset=0.0):
        self.lengths.append(len(pcm16))
        return super().phones(pcm16, offset)


def _long_signal(seconds, rate=16000):
    rng = np.random.default_rng(3)
    x = _room_noise(seconds, -55.0)
    for start in np.arange(0.3, seconds - 1.5, 2.0):
        a = int(start * rate)
        v = _vowelish(1.0 + 0.3 * rng.random())
        x[a:a + len(v)] += v[:len(x) - a]
    return x.astype(np.float32)


def test_long_input_is_decoded_in_bounded_stretches():
    spy = _Spy()
    x = _long_signal(30.0)
    est = phonetic.PhoneticToFap(recogniser=spy, max_stretch_s=3.0)
    n = 0
    for i in range(0, len(x), 1000):                 # small chunks
        n += len(est.feed_arrays(x[i:i + 1000])[0])
        assert len(est._buf) < 3.0 * 16000 + 1000
        assert len(est._segs) < 200
    n += len(est.flush_arrays()[0])
    assert n == phonetic.features_n_blocks(len(x), 30.0)
    assert max(spy.lengths) <= 3.0 * 16000
    assert sum(spy.lengths) == len(x)


def test_chunk_size_does_not_change_the_frames(rec):
    x = _long_signal(12.0)

    def run(step):
        est = phonetic.PhoneticToFap(recogniser=rec, max_stretch_s=4.0)
        parts = [est.feed_arrays(x[i:i + step]) for i in range(0, len(x), step)]
        parts.append(est.flush_arrays())
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    a, b = run(777), run(16000 * 5)
    assert np.array_equal(a[0], np.arange(len(a[0])))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_memory_is_flat_in_the_length(rec):
    def peak(seconds):
        x = _long_signal(seconds)
        est = phonetic.PhoneticToFap(recogniser=rec, max_stretch_s=4.0)
        tracemalloc.start()
        for i in range(0, len(x), 8000):
            est.feed_arrays(x[i:i + 8000])
        est.flush_arrays()
        p = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return p

    assert peak(40.0) < 1.5 * peak(10.0)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("text, match", [
    ("", "empty"), ("  ...  42 ", "empty"),
    ("Дом на холме стоит", "not written in Latin letters"),
    ("ich habe keine Ahnung wovon du sprichst", "does not look like English"),
    ("Le garçon mange une pomme près de la fenêtre", "does not look like English"),
])
def test_bad_transcripts_raise_one_clear_line(text, match):
    with pytest.raises(TranscriptError, match=match) as e:
        phonetic.phonetic_to_fap(np.zeros(16000), 16000, text=text)
    assert "\n" not in str(e.value)


def test_transcript_file_not_utf8(tmp_path):
    p = tmp_path / "talk.txt"
    p.write_bytes("caf\u00e9 au lait".encode("latin-1"))
    with pytest.raises(TranscriptError, match=r"talk.txt: not UTF-8 text \(byte 0xe9 at offset 3\)") as e:
        phonetic.read_transcript(p)
    assert "\n" not in str(e.value)
    q = tmp_path / "ok.txt"
    q.write_bytes("\ufeffFront center\n".encode("utf-8"))
    assert phonetic.read_transcript(q) == "Front center\n"
    with pytest.raises(TranscriptError, match="cannot read"):
        phonetic.read_transcript(tmp_path / "missing.txt")


def test_bad_samples():
    with pytest.raises(FapkitError, match="rate"):
        phonetic.phonetic_to_fap(np.zeros(16000), None)
    with pytest.raises(FapkitError):
        phonetic.phonetic_to_fap(np.full(16000, np.nan), 16000)


# ---------------------------------------------------------------------- pieces
def test_letter_to_sound_rules():
    assert lts.spell("fapkit") == ["f", "ae", "p", "k", "ih", "t"]
    assert lts.spell("knight") == ["n", "ay", "t"]
    assert lts.spell("phone") == ["f", "ow", "n"]
    assert lts.spell("city") == ["s", "ih", "t", "iy"]
    assert lts.spell("Zoë") == lts.spell("zoe")
    known = set(p for v in visemes.PHONE_VISEMES for p in [v])
    for w in ("quixotic", "thought", "brexit", "strasse", "mpeg", "x", "y"):
        assert all(p in known for p in lts.spell(w)), w
    with pytest.raises(FapkitError, match="no letters"):
        lts.spell("42")


def test_transcript_words():
    assert phones.transcript_words("It\u2019s 5 o'clock \u2014 the caf\u00e9's open_now!") == [
        "it's", "o'clock", "the", "cafe's", "open", "now"]


def test_pauses_split_segments():
    segs = [(0.0, 0.5, "aa"), (0.5, 1.0, "m")]
    out = phonetic.apply_pauses(segs, [(0.2, 0.6)])
    assert out == [(0.0, 0.2, "aa"), (0.2, 0.6, "sil"), (0.6, 1.0, "m")]
    assert phonetic.apply_pauses(segs, []) == segs


def test_phone_names():
    assert phones.normalise_phone("AH1") == "ah"
    for filler in ("SIL", "+NSN+", "+SPN+", "+BREATH+", "<sil>", "[NOISE]"):
        assert phones.normalise_phone(filler) == "sil"


def test_boosted_phone_lm_raises_the_ngrams_after_a_bilabial(tmp_path):
    import os
    from pocketsphinx import Config, LogMath, NGramModel
    source = os.path.join(phones._model_path(), "en-us-phone.lm.bin")
    plain, boosted = tmp_path / "plain.arpa", tmp_path / "boosted.arpa"
    config, logmath = Config(), LogMath()      # kept alive while the model is written
    NGramModel(config, logmath, source).write(str(plain), NGramModel.str_to_type("arpa"))
    phones.boosted_phone_lm(source, str(boosted), 0.7)

    def ngrams(path):
        # pocketsphinx writes "log10 p<TAB>w1<TAB>...<TAB>wN[<TAB>back-off]"
        out, order = {}, 0
        for line in path.read_text().splitlines():
            if line.startswith("\\") and line.endswith("-grams:"):
                order = int(line[1])
            elif order and "\t" in line:
                f = line.split("\t")
                out[tuple(f[1:1 + order])] = (float(f[0]), f[1 + order:])
        return out

    a, b = ngrams(plain), ngrams(boosted)
    assert a.keys() == b.keys() and len(a) > 20000
    raised = 0
    for words, (p, backoff) in a.items():
        q, backoff2 = b[words]
        assert backoff2 == backoff                       # back-off weights untouched
        if {"M", "B", "P"}.intersection(words[:-1]):      # a bilabial in the history
            assert q == pytest.approx(p + 0.7, abs=1e-4)
            raised += 1
        else:
            assert q == p
    assert raised > 1000
    assert not list(tmp_path.glob("*.plain"))          # its scratch copy is gone



def test_the_boosted_lm_file_is_written_again_when_it_has_gone():
    import os
    import shutil
    source = os.path.join(phones._model_path(), "en-us-phone.lm.bin")
    path = phones._boosted_lm_file(source, 1.0)
    assert phones._boosted_lm_file(source, 1.0) == path          # once per process ...
    shutil.rmtree(os.path.dirname(path))                         # ... unless it was removed
    again = phones._boosted_lm_file(source, 1.0)
    assert os.path.exists(again)
    assert phones.Recogniser("allphone").phones(np.zeros(16000, np.int16)) == [(0.0, 1.0, "sil")]


def test_long_runs_are_the_runs_of_true_at_least_that_long():
    q = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1], bool)
    assert phonetic.long_runs(q, 2) == [(0, 2), (3, 6)]
    assert phonetic.long_runs(q, 3) == [(3, 6)]
    assert phonetic.long_runs(q, 1) == [(0, 2), (3, 6), (8, 9)]
    assert phonetic.long_runs(np.zeros(0, bool), 1) == []
