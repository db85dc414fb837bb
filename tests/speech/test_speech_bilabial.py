"""The lip-closure detector (fapkit/speech/bilabial.py): framing, streaming, the weights file,
and its closures in ``auto``. Known answers only; tools/eval_speech.py measures it on real
speech."""
import json

import numpy as np
import pytest

from fapkit import spec
from fapkit.errors import FapkitError
from fapkit.speech import bilabial, phonetic

JAW = spec.fap("open_jaw").index


def _voice(seconds=2.0, seed=0):
    """A pulse train through two formants, on and off: enough spectrum to move the network."""
    from scipy import signal
    rate = 16000
    n = int(seconds * rate)
    src = np.zeros(n)
    src[::rate // 120] = 1.0
    y = np.zeros(n)
    for f, bw in ((500, 80), (1500, 120)):
        r = np.exp(-np.pi * bw / rate)
        y += signal.lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * f / rate), r * r], src)
    y *= (np.sin(2 * np.pi * 1.5 * np.arange(n) / rate) > -0.3)
    y += 1e-3 * np.random.default_rng(seed).standard_normal(n)
    return (0.3 * y / np.abs(y).max()).astype(np.float32)


def test_frames_are_whole_windows_every_10_ms():
    assert bilabial.n_frames(bilabial.WIN - 1) == 0
    assert bilabial.n_frames(bilabial.WIN) == 1
    assert bilabial.n_frames(16000) == 1 + (16000 - bilabial.WIN) // bilabial.HOP
    t, p = bilabial.detect(_voice(1.0))
    assert len(t) == len(p) == bilabial.n_frames(16000)
    assert t[0] == pytest.approx(bilabial.WIN / 2 / 16000)
    assert np.allclose(np.diff(t), bilabial.FRAME_S)
    assert p.shape == (len(t), 3) and np.all((p >= 0) & (p <= 1))
    assert np.allclose(p.sum(axis=1), 1.0)


def test_the_mel_bank_covers_80_hz_to_5_khz():
    bank = bilabial.mel_bank()
    f = np.fft.rfftfreq(bilabial.NFFT, 1 / 16000)
    used = f[bank.sum(axis=0) > 0]
    assert used.min() >= bilabial.FMIN and used.max() <= bilabial.FMAX
    assert bank.shape == (bilabial.NMEL, bilabial.NFFT // 2 + 1)


def test_the_probabilities_do_not_depend_on_the_chunk_size():
    x = _voice(3.0)
    whole = bilabial.detect(x)
    for step in (777, 160, 16000):
        d = bilabial.BilabialDetector()
        parts = [d.feed(x[i:i + step]) for i in range(0, len(x), step)] + [d.flush()]
        t = np.concatenate([q[0] for q in parts])
        p = np.concatenate([q[1] for q in parts])
        assert np.array_equal(t, whole[0])
        assert np.allclose(p, whole[1], rtol=0, atol=1e-12)


def test_a_frame_waits_only_for_its_lookahead():
    d = bilabial.BilabialDetector()
    n = 50
    t, _ = d.feed(np.zeros(bilabial.WIN + (n - 1) * bilabial.HOP, np.float32) + 1e-3)
    assert len(t) == n - d.lookahead
    t2, _ = d.flush()
    assert len(t2) == d.lookahead


def test_the_shipped_weights_say_how_they_were_made():
    w = bilabial.load_weights()
    meta = json.loads(str(w["meta"]))
    assert meta["command"].startswith("python tools/train_bilabial.py")
    assert 0.5 < meta["val_auc"] <= 1.0
    assert w["w0"].shape[1] == bilabial.NMEL + 1 and w["prior"].shape == (bilabial.NMEL,)


def test_a_bad_weights_file_is_named(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, prior=np.zeros(40))
    with pytest.raises(FapkitError, match="bad.npz.*missing"):
        bilabial.load_weights(bad)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FapkitError, match="junk.npz"):
        bilabial.load_weights(tmp_path / "junk.npz")


def test_feed_after_flush_is_an_error():
    d = bilabial.BilabialDetector()
    d.flush()
    with pytest.raises(FapkitError, match="after flush"):
        d.feed(np.zeros(100))
    with pytest.raises(FapkitError, match="twice"):
        d.flush()


def test_a_detected_closure_shuts_the_lips_and_leaves_the_jaw():
    times = (np.arange(30) + 0.5) / 30
    segs = [(0.0, 1.0, "aa")]
    dt = (np.arange(100) * bilabial.HOP + bilabial.WIN / 2) / 16000
    dp = np.zeros(100)
    k = int(np.argmin(np.abs(dt - times[15])))
    dp[k] = phonetic.DETECTOR_PROBABILITY
    plain, _ = phonetic.fap_frames(segs, times, False)
    closed, _ = phonetic.fap_frames(segs, times, False, detector_pp=(dt, dp))
    assert np.array_equal(closed[:, JAW], plain[:, JAW])
    lower = spec.fap("raise_b_midlip").index
    assert closed[15, lower] > plain[15, lower]                  # the lower lip comes up
    far = np.abs(times - dt[k]) > phonetic.PP_REACH_S
    assert np.array_equal(closed[far], plain[far])
    dp[k] = phonetic.DETECTOR_PROBABILITY - 1e-6                 # below the threshold: nothing
    same, _ = phonetic.fap_frames(segs, times, False, detector_pp=(dt, dp))
    assert np.array_equal(same, plain)


def test_the_detector_s_pause_runs_become_pauses(monkeypatch):
    from fapkit.speech import phones
    est = phonetic.PhoneticToFap(recogniser=phones.Recogniser(), network=None)
    est.detector = bilabial.BilabialDetector()            # as auto has it
    est._det_t = (np.arange(100) * bilabial.HOP + bilabial.WIN / 2) / 16000
    est._det_p = np.zeros((100, 3))
    est._det_p[20:35, bilabial.PAUSE] = phonetic.DETECTOR_PAUSE_PROBABILITY  # 150 ms: a pause
    est._det_p[50:55, bilabial.PAUSE] = 1.0                                  # 50 ms: too short
    runs = est._detector_pauses(0.0, 1.0)
    assert len(runs) == 1
    a, b = runs[0]
    assert a == pytest.approx(est._det_t[20] - 0.005) and b == pytest.approx(est._det_t[34] + 0.005)
    assert est._detector_pauses(0.3, 1.0) == []                  # only frames inside the stretch


def test_auto_with_the_detector_does_not_depend_on_the_chunk_size(monkeypatch):
    from fapkit.speech import phones
    from fapkit.speech.estimator import blend_network
    monkeypatch.setattr(phonetic, "DETECTOR_PROBABILITY", 0.2)      # closures on this signal
    x = _voice(6.0)
    t, p = bilabial.detect(x)
    # both kinds of detector decision happen here (so the test is not trivially equal)
    assert np.any(p[:, bilabial.BILABIAL] >= 0.2)
    assert np.any(p[:, bilabial.PAUSE] >= phonetic.DETECTOR_PAUSE_PROBABILITY)

    def run(step, max_stretch):
        est = phonetic.PhoneticToFap(recogniser=phones.Recogniser(), network=blend_network(30.0),
                                     max_stretch_s=max_stretch)
        parts = [est.feed_arrays(x[i:i + step]) for i in range(0, len(x), step)]
        parts.append(est.flush_arrays())
        return np.concatenate([q[0] for q in parts]), np.concatenate([q[1] for q in parts])

    for max_stretch in (2.0, 16.0):       # stretches cut inside the audio, and one stretch
        a = run(777, max_stretch)
        b = run(16000 * 6, max_stretch)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert np.any(a[1][:, JAW] > 0) and np.any(a[1][:, JAW] == 0)


def test_the_streaming_detector_has_20_ms_frames_float32_and_no_chunk_dependence():
    from fapkit.speech.estimator import STREAM_DETECTOR
    d = bilabial.BilabialDetector(STREAM_DETECTOR)
    assert d.hop == 320 and d.frame_s == pytest.approx(0.02) and d.dtype == np.float32
    x = _voice(3.0)
    t, p = bilabial.detect(x, STREAM_DETECTOR)
    assert len(t) == bilabial.n_frames(len(x), 320)
    assert np.allclose(np.diff(t), 0.02)
    for step in (333, 16000):
        d = bilabial.BilabialDetector(STREAM_DETECTOR)
        parts = [d.feed(x[i:i + step]) for i in range(0, len(x), step)] + [d.flush()]
        assert np.array_equal(np.concatenate([q[0] for q in parts]), t)
        # to rounding: a matrix product's last bit can depend on how many rows it has
        assert np.allclose(np.concatenate([q[1] for q in parts]), p, rtol=0, atol=1e-12)


def test_float32_log_mel_is_the_float64_one_to_single_precision():
    frames = np.random.default_rng(1).standard_normal((20, bilabial.WIN)) * 0.1
    a = bilabial.log_mel(frames)
    b = bilabial.log_mel(frames, np.float32)
    assert b.dtype == np.float64 and np.allclose(a, b, atol=1e-4)


def test_frames_of_audio_shorter_than_a_window_are_none():
    assert bilabial.frames(np.zeros(bilabial.WIN - 1)).shape == (0, bilabial.WIN)
    d = bilabial.BilabialDetector()
    t, p = d.feed(np.zeros(100))
    assert len(t) == 0 and p.shape == (0, 3)
