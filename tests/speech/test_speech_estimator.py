"""The streaming estimator (estimator.py): streaming == batch, latency, errors, shipped weights."""
from importlib import resources

import numpy as np
import pytest
import soundfile as sf

from fapkit import spec
from fapkit.errors import AudioWarning, FapkitError
from fapkit.speech import SpeechToFap, speech_to_fap
from fapkit.speech.corpus import load_wav16
from fapkit.stream import FapSequence

SAMPLE = resources.files("fapkit") / "data" / "sample.wav"
PHONES = resources.files("fapkit") / "data" / "sample_phones.txt"
JAW = spec.fap("open_jaw")


def _speechy(n, rate=16000, seed=0):
    """Noise bursts with pauses: a speech-like test signal, float32 (n,)."""
    rng = np.random.default_rng(seed)
    env = np.repeat(rng.uniform(0, 1, n // 800 + 1) > 0.4, 800)[:n] * rng.uniform(0.05, 0.5)
    from scipy.signal import lfilter
    return (lfilter([1], [1, -1.2, 0.5], rng.standard_normal(n)) * env * 0.1).astype(np.float32)


def _stream(est, x, rng, max_chunk):
    frames, i = [], 0
    while i < len(x):
        k = int(rng.integers(1, max_chunk))
        frames += est.feed(x[i:i + k])
        i += k
    frames += est.flush()
    return FapSequence.from_frames(frames, est.fps)


@pytest.mark.parametrize("weights", ["paper", "context"])
def test_streaming_equals_batch_random_chunks(weights):
    x = _speechy(16000 * 4)
    batch = speech_to_fap(x, 16000, weights=weights)
    rng = np.random.default_rng(1)
    for max_chunk in (50, 700, 9000):
        assert _stream(SpeechToFap(weights), x, rng, max_chunk) == batch


def test_streaming_equals_batch_at_44k():
    from scipy.signal import resample_poly
    x = resample_poly(_speechy(16000 * 3, seed=4), 441, 160).astype(np.float32)
    batch = speech_to_fap(x, 44100, method="network")
    got = _stream(SpeechToFap(rate=44100), x, np.random.default_rng(2), 5000)
    assert got == batch and len(batch) == 90


def test_latency_at_most_two_frames():
    x = _speechy(16000 * 2, seed=5)
    for weights in ("paper", "context"):
        est = SpeechToFap(weights)
        assert est.latency_frames <= 2
        from fapkit.speech.features import block_boundaries
        b = block_boundaries(0, 60, 30, 16000)
        emitted = 0
        for i in range(60):                        # feed exactly one block at a time
            emitted += len(est.feed(x[b[i]:b[i + 1]]))
            assert emitted >= (i + 1) - 2          # frames out lag blocks in by <= 2
            assert emitted == max(0, i + 1 - est.latency_frames)
        assert emitted + len(est.flush()) == 60


def test_frame_numbers_fields_and_visemes():
    seq = speech_to_fap(_speechy(16000 * 2), 16000, method="network")
    assert len(seq) == 60 and seq.frame_numbers.tolist() == list(range(60))
    assert seq.faps_used() == [1, 3, 6, 7, 12, 13]
    assert seq.viseme[:, 0].max() <= 14 and seq.viseme[:, 2].max() <= 63
    no_vis = speech_to_fap(_speechy(16000 * 2), 16000, visemes=False, method="network")
    assert no_vis.faps_used() == [3, 6, 7, 12, 13]
    assert np.array_equal(no_vis.values, seq.values)


def test_silence_is_neutral():
    seq = speech_to_fap(np.zeros(16000, np.float32), 16000)
    assert np.all(seq.values == 0)
    assert np.all(seq.viseme[:, 0] == 0)          # sil


def test_too_short_and_bad_input():
    with pytest.raises(FapkitError, match="shorter than one block"):
        speech_to_fap(np.zeros(500, np.float32), 16000)
    with pytest.raises(FapkitError, match="pass rate="):
        speech_to_fap(np.zeros(500, np.float32))
    est = SpeechToFap()
    with pytest.raises(FapkitError, match="NaN"):
        est.feed(np.array([0.0, np.nan], np.float32))
    est.flush()
    with pytest.raises(FapkitError, match="after flush"):
        est.feed(np.zeros(10, np.float32))
    with pytest.raises(FapkitError, match="below 8000 Hz"):
        SpeechToFap(rate=4000)


def test_stereo_chunk_mixed_with_warning():
    x = _speechy(16000)
    with pytest.warns(AudioWarning, match="mixed down"):
        seq = speech_to_fap(np.stack([x, x], axis=1), 16000)
    assert seq == speech_to_fap(x, 16000)


def test_file_input(tmp_path):
    p = tmp_path / "x.flac"
    sf.write(p, _speechy(16000), 16000)
    assert speech_to_fap(p) == speech_to_fap(load_wav16(p), 16000)


def _phones():
    rows = [ln.split() for ln in PHONES.read_text().splitlines() if not ln.startswith("#")]
    return [(float(a), float(b), p) for a, b, p in rows]


def test_shipped_weights_on_the_sample():
    """Smoke test: open_jaw ~ 0 in the sample's pauses, clearly open in its vowels."""
    seq = speech_to_fap(SAMPLE)
    jaw = seq.values[:, JAW.index]
    t = (np.arange(len(seq)) + 0.5) / seq.fps
    vowels = {"aa", "ae", "ah", "ao", "aw", "ay", "eh", "ey", "ow", "oy"}
    in_vowel = np.zeros(len(t), bool)
    in_pause = np.zeros(len(t), bool)
    for a, b, p in _phones():
        if p in vowels and b - a > 0.06:
            in_vowel |= (t > a + 0.02) & (t < b - 0.02)
        if p == "pau" and b - a > 0.15:
            in_pause |= (t > a + 0.07) & (t < b - 0.07)   # away from the coarticulated edges
    assert in_vowel.sum() > 20 and in_pause.sum() > 5
    assert np.all(jaw[in_pause] < 0.05 * (JAW.typical_max - JAW.typical_min))
    assert np.median(jaw[in_vowel]) > 0.15 * JAW.typical_max
    assert np.corrcoef(jaw, in_vowel)[0, 1] > 0.3


def test_weights_carry_their_run_time_settings():
    from fapkit.speech.network import load_network

    net = load_network("context")
    net.meta = dict(net.meta, pause_tau=0.01, bilabial_closure=2.0)
    est = SpeechToFap(weights=net)
    assert est.pause_tau == 0.01 and est._closure == 2.0
    assert SpeechToFap(weights=net, pause_tau=0.05).pause_tau == 0.05
    paper = SpeechToFap(weights="paper")
    assert paper.pause_tau == 0.03 and paper._closure == 0.0 and paper.pauses == "energy"


def test_the_streaming_detector_runs_for_networks_with_look_ahead_only():
    from fapkit.speech.estimator import blend_network
    assert SpeechToFap()._det is not None                 # the shipped default
    assert SpeechToFap("paper")._det is None              # the paper's network stays the paper's
    assert blend_network(30.0)._det is None               # auto runs its own detector
    x = _speechy(16000 * 2, seed=3)
    est = SpeechToFap("paper", detector=False)
    assert speech_to_fap(x, 16000, weights="paper") == \
        FapSequence.from_frames(est.feed(x) + est.flush(), 30.0)


def test_the_detector_s_pauses_and_closures(monkeypatch):
    from fapkit.speech import estimator, visemes
    from test_speech_bilabial import _voice
    x = _voice(3.0)
    off = speech_to_fap(x, 16000, method="network", detector=False)
    monkeypatch.setattr(estimator, "DETECTOR_PAUSE_PROBABILITY", 2.0)
    monkeypatch.setattr(estimator, "DETECTOR_PP_PROBABILITY", 2.0)
    assert speech_to_fap(x, 16000, method="network") == off        # never: the same frames
    monkeypatch.setattr(estimator, "DETECTOR_PP_PROBABILITY", 0.0)  # always: FAP 1 PP
    pp = speech_to_fap(x, 16000, method="network")
    v1 = pp.viseme[:, 0]
    not_pause = off.viseme[:, 0] != visemes.viseme_number("sil")
    assert np.all(v1[not_pause] == visemes.viseme_number("PP"))
    assert np.array_equal(pp.values, off.values)                   # open_jaw untouched
    monkeypatch.setattr(estimator, "DETECTOR_PAUSE_PROBABILITY", 0.0)   # everywhere a pause
    shut = speech_to_fap(x, 16000, method="network")
    assert np.all(shut.values[1:-1] == 0)
    assert np.all(shut.viseme[1:-1, 0] == visemes.viseme_number("sil"))


def test_streaming_equals_batch_with_the_detector_s_decisions(monkeypatch):
    from fapkit.speech import estimator
    from test_speech_bilabial import _voice      # voiced: the network opens the mouth on it
    monkeypatch.setattr(estimator, "DETECTOR_PP_PROBABILITY", 0.1)
    monkeypatch.setattr(estimator, "DETECTOR_PAUSE_PROBABILITY", 0.3)
    x = _voice(6.0)
    batch = speech_to_fap(x, 16000, method="network")
    off = speech_to_fap(x, 16000, method="network", detector=False)
    changed = (batch.values != off.values).any(axis=1) | (batch.viseme != off.viseme).any(axis=1)
    assert changed.sum() >= 10                                     # the detector did something
    rng = np.random.default_rng(3)
    for max_chunk in (50, 700, 9000):
        assert _stream(SpeechToFap(), x, rng, max_chunk) == batch
