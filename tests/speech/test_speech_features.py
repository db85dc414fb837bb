"""Block boundaries, energy (eq. 8) and LPC / Levinson-Durbin (fapkit/speech/features.py)."""
from fractions import Fraction

import numpy as np
import pytest
from scipy.linalg import solve_toeplitz

from fapkit.errors import FapkitError
from fapkit.speech import features as F


def test_levinson_matches_solve_toeplitz():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((20, 700)) * rng.uniform(0.1, 3, (20, 1))
    x = np.cumsum(x, axis=1) * 0.1 + x                        # coloured spectra
    r = F._autocorr(x, 10)
    a, err, refl = F.levinson(r)
    for i in range(len(r)):
        assert np.allclose(a[i], solve_toeplitz(r[i, :10], -r[i, 1:11]), atol=1e-10)
        # prediction error power: r0 + sum a_k r_k
        assert err[i] == pytest.approx(r[i, 0] + a[i] @ r[i, 1:11], rel=1e-9)
    assert np.all(np.abs(refl) < 1)


def test_ar2_process_recovers_coefficients():
    rng = np.random.default_rng(1)
    n = 100_000
    e = rng.standard_normal(n)
    from scipy.signal import lfilter
    s = lfilter([1.0], [1.0, -1.3, 0.6], e)                   # s_t = 1.3 s_{t-1} - 0.6 s_{t-2} + e_t
    a, _, _ = F.levinson(F._autocorr(s[None, :], 2))
    assert np.allclose(a[0], [-1.3, 0.6], atol=0.02)


def test_block_boundaries_exact_over_long_input():
    # 30 fps at 16 kHz: 533.33 samples; ten hours of blocks
    i = np.array([0, 1, 2, 3, 10**6, 10**6 + 1, 1_080_000], np.int64)
    b = F.block_boundaries(0, 1_080_000, 30, 16000)
    for k in i:
        assert b[k] == int(Fraction(k * 16000, 30) + Fraction(1, 2))    # floor(k M + 1/2)
    lengths = np.diff(b)
    assert set(np.unique(lengths)) == {533, 534}
    assert b[-1] == 1_080_000 * 16000 // 30                   # no drift after 10 hours
    b2 = F.block_boundaries(999_990, 1_000_010, 30, 16000)
    assert np.array_equal(b2, b[999_990:1_000_011])


def test_block_boundaries_ntsc_rate():
    b = F.block_boundaries(0, 2997, 29.97, 16000)
    assert b[-1] == 16000 * 100                                # 2997 blocks = 100 s exactly


def test_bad_fps():
    with pytest.raises(FapkitError, match="positive"):
        F.block_boundaries(0, 3, 0, 16000)


def test_energy_of_known_sine():
    # 32 fps -> 500-sample blocks holding 5 whole periods of 160 Hz: mean square = A^2 / 2
    A = 0.4
    x = A * np.sin(2 * np.pi * 160 * np.arange(16000) / 16000)
    f = F.features(x, fps=32)
    assert len(f["energy"]) == 32
    assert np.allclose(f["energy"], A * A / 2, rtol=1e-9)
    assert np.allclose(f["energy_db"], 10 * np.log10(A * A / 2 + F.ENERGY_FLOOR))


def test_silence_gives_zero_lpc_and_floor_energy():
    f = F.features(np.zeros(16000), fps=30)
    assert len(f["lpc"]) == 30
    assert np.all(f["lpc"] == 0) and np.all(f["energy"] == 0)
    assert np.allclose(f["energy_db"], -100.0)


def test_block_count_and_partial_block_dropped():
    f = F.features(np.ones(1066), fps=30)                    # b(2) = 1067 > 1066
    assert len(f["energy"]) == 1
    f = F.features(np.ones(1067), fps=30)
    assert len(f["energy"]) == 2


def test_streaming_features_equal_batch():
    rng = np.random.default_rng(2)
    x = (rng.standard_normal(50_000) * np.repeat(rng.uniform(0, 0.3, 50), 1000)).astype(np.float32)
    batch = F.features(x, fps=30)
    fx = F.FeatureExtractor(30)
    parts, i = [], 0
    while i < len(x):
        k = int(rng.integers(1, 3000))
        parts.append(fx.feed(x[i:i + k]))
        i += k
    for key in ("energy", "energy_db", "peak_db", "lpc", "inputs", "inputs_reflection"):
        got = np.concatenate([p[key] for p in parts])
        # same arithmetic per block; SIMD reductions may round the last bit differently
        # depending on the memory alignment of the chunk, hence allclose at 1e-12
        assert got.shape == batch[key].shape
        assert np.allclose(got, batch[key], rtol=1e-12, atol=1e-12), key


def test_lpc_of_block_matches_direct_computation():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(16000)
    f = F.features(x, fps=30)
    b = F.block_boundaries(0, 5, 30, 16000)
    emph = np.concatenate([[x[0]], x[1:] - F.PRE_EMPHASIS * x[:-1]])
    for i in range(5):
        seg = emph[b[i]:b[i + 1]] * np.hamming(b[i + 1] - b[i])
        r = np.array([seg[:len(seg) - k] @ seg[k:] for k in range(11)])
        r[0] = r[0] * (1 + F.NOISE_FLOOR_REL) + F.NOISE_FLOOR_ABS
        assert np.allclose(f["lpc"][i], solve_toeplitz(r[:10], -r[1:]), atol=1e-9)
        assert f["energy"][i] == pytest.approx(np.mean(x[b[i]:b[i + 1]] ** 2))
