"""``auto`` without a transcript: the phonetic estimator with both methods' frames combined into
open_jaw (autojaw), the network's PP closing the lips, and steady noise subtracted before
decoding (denoise.py). Known answers only; tools/eval_speech.py measures accuracy on real
speech."""
import warnings

import numpy as np
import pytest

from fapkit import spec
from fapkit.errors import AudioWarning
from fapkit.speech import autojaw, denoise, phones, phonetic
from fapkit.speech.estimator import blend_network, blends_network, speech_to_fap

pytest.importorskip("pocketsphinx")

JAW = spec.fap("open_jaw").index
TOP = spec.fap("open_jaw").typical_max


def _speechlike(seconds=3.0, rate=16000, seed=0):
    """Syllables: a 130 Hz pulse train through a vowel formant, on and off every 0.25 s."""
    from scipy import signal
    n = int(seconds * rate)
    src = np.zeros(n)
    src[::rate // 130] = 1.0
    r = np.exp(-np.pi * 100 / rate)
    y = signal.lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * 700 / rate), r * r], src)
    env = (np.sin(2 * np.pi * 2 * np.arange(n) / rate) > 0).astype(float)
    y = y * env
    return (0.3 * y / np.abs(y).max()).astype(np.float32)


def test_the_combination_keeps_the_closed_phonetic_jaw_and_fits_the_open_one():
    p = np.array([0.0, 0.01 * TOP, 0.02 * TOP, 0.3 * TOP, 0.5 * TOP])
    X = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.0, -1.0]])
    w = np.array([100.0, 50.0])
    out = autojaw.combine(p, X, w)
    assert np.array_equal(out[:3], p[:3])              # pauses and bilabials stay shut
    assert out[3] == 100.0 and out[4] == 0.0            # X @ w, never below 0


def test_autojaw_features_and_a_fit_with_a_known_answer():
    rng = np.random.default_rng(0)
    n = 400
    ph = rng.uniform(0, 600, (n, len(phonetic.OUTPUT_FAPS)))
    nv = rng.uniform(0, 600, (n, 5))
    pv, nvis = rng.integers(0, 15, n), rng.integers(0, 15, n)
    X = autojaw.features(ph, pv, nv, nvis)
    assert X.shape == (n, autojaw.n_features(len(phonetic.OUTPUT_FAPS), 5))
    k = len(phonetic.OUTPUT_FAPS) + 5
    assert np.array_equal(X[np.arange(n), k + pv], np.ones(n))          # the one-hots
    assert np.all(X[:, k:k + 15].sum(axis=1) == 1) and np.all(X[:, -1] == 1)
    w = rng.normal(size=X.shape[1])
    # each one-hot block sums to the constant column, so only the predictions are unique
    assert np.allclose(X @ autojaw.fit(X, X @ w, ridge=1e-9), X @ w, atol=1e-6)
    shipped = autojaw.weights()
    assert shipped.shape == (X.shape[1],) and np.all(np.isfinite(shipped))


def test_auto_blends_only_without_a_transcript_or_weights():
    assert blends_network("auto")
    assert not blends_network("auto", text="hello")
    assert not blends_network("auto", weights="paper")
    assert not blends_network("phonetic") and not blends_network("network")


def _run(x, network, step, fap1=False):
    est = phonetic.PhoneticToFap(recogniser=phones.Recogniser(), network=network)
    parts = [est.feed_arrays(x[i:i + step]) for i in range(0, len(x), step)]
    parts.append(est.flush_arrays())
    out = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    return out + (np.concatenate([p[2] for p in parts]),) if fap1 else out


def test_auto_is_the_phonetic_frames_with_the_combined_jaw(monkeypatch):
    # the detector's pauses change the phonetic segments (its own tests); here only the jaw
    monkeypatch.setattr(phonetic, "DETECTOR_PAUSE_PROBABILITY", 2.0)
    x = _speechlike(4.0)
    fr, pure, vis1 = _run(x, None, 16000 * 5, fap1=True)
    fr2, auto = _run(x, blend_network(30.0), 16000 * 5)
    net = blend_network(30.0)
    a, b = net.feed_arrays(x), net.flush_arrays()
    nv, nvis = np.concatenate([a[1], b[1]])[:len(fr)], np.concatenate([a[2], b[2]])[:len(fr), 0]
    assert np.array_equal(fr, fr2) and np.array_equal(fr, np.arange(len(fr)))
    # the jaw is autojaw.combine of both frames (the lips are placed against it, so only the
    # jaw is compared exactly, to the rounding of FAPU)
    cols = [spec.fap(k).index for k in phonetic.OUTPUT_FAPS]
    X = autojaw.features(pure[:, cols], vis1[:, 0], nv, nvis)
    want = autojaw.combine(pure[:, JAW], X, autojaw.weights())
    assert np.max(np.abs(auto[:, JAW] - want)) <= 1
    assert np.any(auto[:, JAW] != pure[:, JAW])


def test_the_blend_does_not_depend_on_the_chunk_size():
    x = _speechlike(5.0)
    a = _run(x, blend_network(30.0), 777)
    b = _run(x, blend_network(30.0), 16000 * 5)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_speech_to_fap_auto_equals_the_file_path(tmp_path):
    import soundfile as sf
    from fapkit.speech.files import speech_file_to_sequence
    x = _speechlike(3.0)
    sf.write(tmp_path / "s.wav", x, 16000, subtype="FLOAT")
    a = speech_to_fap(x, 16000)
    b = speech_file_to_sequence(tmp_path / "s.wav")
    assert np.array_equal(a.held(), b.held())


def test_steady_noise_is_subtracted_and_clean_audio_is_left_alone():
    rng = np.random.default_rng(3)
    x = _speechlike(3.0)
    noise = (rng.standard_normal(len(x)) * 10 ** (-26 / 20)).astype(np.float32)
    noisy = x + noise
    y = denoise.NoiseSuppressor()(noisy, phonetic.frame_energy_db(noisy))
    assert y is not noisy
    off = np.sin(2 * np.pi * 2 * np.arange(len(x)) / 16000) <= 0        # the syllables' gaps
    off[:1024] = off[-1024:] = False
    before = np.mean(noisy[off] ** 2)
    after = np.mean(y[off] ** 2)
    # the noise in the gaps drops (a mild subtraction: ~0.42 of its mean power, module doc)
    assert 10 * np.log10(before / after) > 2
    on = ~off
    on[:1024] = on[-1024:] = False
    # the speech keeps most of its energy
    assert np.mean(y[on] ** 2) > 0.5 * np.mean(x[on] ** 2)
    assert denoise.NoiseSuppressor()(x, phonetic.frame_energy_db(x)) is x             # wide range: decoded as it is


def test_a_pause_earlier_in_the_file_shows_the_floor_of_continuous_speech():
    """Continuous speech has a small range of its own; after a stretch with a pause, the
    file's floor is known and the speech is decoded as it is."""
    rng = np.random.default_rng(4)
    floor = (rng.standard_normal(32000) * 10 ** (-70 / 20)).astype(np.float32)
    t = np.arange(48000) / 16000
    tone = 0.2 * np.sin(2 * np.pi * 220 * t) * (0.6 + 0.4 * np.sin(2 * np.pi * 3 * t))
    speech = tone.astype(np.float32)                              # no pause: range ~9 dB
    energy = phonetic.frame_energy_db
    assert denoise.NoiseSuppressor()(speech, energy(speech)) is not speech   # alone: looks noisy
    s = denoise.NoiseSuppressor()
    first = np.concatenate([floor, _speechlike(1.0)])
    s(first, energy(first))
    assert s(speech, energy(speech)) is speech


def test_auto_opens_on_speech_under_steady_noise():
    """The phone loop hears much of noisy speech as silence; cleaned, it opens the mouth on
    the syllables and keeps it shut in the gaps between them."""
    rng = np.random.default_rng(5)
    x = np.concatenate([np.zeros(8000, np.float32), _speechlike(4.0), np.zeros(8000, np.float32)])
    x = x + (rng.standard_normal(len(x)) * 10 ** (-26 / 20)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        seq = speech_to_fap(x, 16000, method="phonetic")
    jaw = seq.held()[:, JAW]
    assert jaw[:12].max() == 0                           # the leading half second of noise
    assert np.mean(jaw[20:130] > 0.05 * TOP) > 0.3       # opens on the syllables


def test_the_blended_network_does_not_repeat_the_audio_warnings():
    x = np.clip(_speechlike(2.0) * 8, -1, 1)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        speech_to_fap(x, 16000)
    clipped = [w for w in got if "full scale" in str(w.message)]
    assert len(clipped) == 1


def test_network_closure_is_one_over_a_pp_block_and_zero_beyond_its_reach():
    block = 1 / 30
    pp_t = np.arange(10) * block + block / 2
    pp = np.zeros(10)
    pp[4] = phonetic.NETWORK_PP_PROBABILITY                  # reaches the threshold
    pp[8] = phonetic.NETWORK_PP_PROBABILITY - 1e-6           # does not
    t = np.array([pp_t[4], pp_t[4] + block / 2, pp_t[4] + block / 2 + 0.015,
                  pp_t[4] + phonetic.PP_REACH_S + 1e-6, pp_t[8]])
    g = phonetic.network_closure(t, pp_t, pp, block)
    assert g[0] == 1.0 and g[1] == 1.0                       # over the whole block
    assert g[2] == pytest.approx(np.exp(-1.0))               # one CLOSURE_TAU past its edge
    assert g[3] == 0.0 and g[4] == 0.0                       # beyond the reach; below it


def test_network_pp_closes_the_lips_and_leaves_the_jaw():
    from fapkit.speech import visemes
    times = (np.arange(30) + 0.5) / 30
    segs = [(0.0, 1.0, "aa")]
    pp = np.zeros(30)
    pp[15] = 0.9
    plain, _ = phonetic.fap_frames(segs, times, False)
    closed, _ = phonetic.fap_frames(segs, times, False, None, (times, pp, 1 / 30))
    assert np.array_equal(closed[:, JAW], plain[:, JAW])
    lower = spec.fap("raise_b_midlip").index                 # FAP 5: lower lip up
    ku, kl = visemes.JAW_COMPENSATION["PP"]
    assert closed[15, lower] - plain[15, lower] == pytest.approx(kl * plain[15, JAW], abs=1)
    far = np.abs(times - times[15]) > phonetic.PP_REACH_S
    assert np.array_equal(closed[far], plain[far])


def test_the_pp_closure_does_not_depend_on_the_chunk_size(monkeypatch):
    monkeypatch.setattr(phonetic, "NETWORK_PP_PROBABILITY", 0.02)    # closures wherever PP shows
    x = _speechlike(5.0)
    a = _run(x, blend_network(30.0), 777)
    b = _run(x, blend_network(30.0), 16000 * 5)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    monkeypatch.setattr(phonetic, "NETWORK_PP_PROBABILITY", 2.0)     # never
    c = _run(x, blend_network(30.0), 16000 * 5)
    assert np.array_equal(a[1][:, JAW], c[1][:, JAW]) and not np.array_equal(a[1], c[1])
