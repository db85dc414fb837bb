"""The speech producer's audio loading and checks (fapkit/speech/audio.py)."""
import warnings

import numpy as np
import pytest
import soundfile as sf
from scipy import signal

from fapkit.errors import AudioWarning, DecodeError, FapkitError
from fapkit.speech import audio


def _tone(n, rate=16000, f=220.0, amp=0.3):
    return (amp * np.sin(2 * np.pi * f * np.arange(n) / rate)).astype(np.float32)


def test_load_16k_mono_no_warning(tmp_path):
    p = tmp_path / "a.wav"
    sf.write(p, _tone(8000), 16000, subtype="PCM_16")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x, rate = audio.load_audio(p)
    assert rate == 16000 and x.dtype == np.float32 and x.shape == (8000,)
    assert np.allclose(x, _tone(8000), atol=1e-4)


def test_stereo_is_mixed_with_warning(tmp_path):
    p = tmp_path / "s.wav"
    st = np.stack([_tone(4000), np.zeros(4000, np.float32)], axis=1)
    sf.write(p, st, 16000, subtype="FLOAT")
    with pytest.warns(AudioWarning, match="2 channels mixed down to mono"):
        x, _ = audio.load_audio(p)
    assert np.allclose(x, 0.5 * _tone(4000), atol=1e-6)


def test_resampling_warns_and_matches_scipy(tmp_path):
    p = tmp_path / "r.flac"
    x44 = _tone(44100, 44100)
    sf.write(p, x44, 44100, subtype="PCM_24")
    with pytest.warns(AudioWarning, match="resampled from 44100 Hz to 16000 Hz"):
        x, _ = audio.load_audio(p)
    ref = signal.resample_poly(sf.read(p, dtype="float32")[0].astype(np.float64), 160, 441)
    assert len(x) == len(ref) == 16000
    assert np.max(np.abs(x - ref)) < 1e-6


def test_odd_rate_warns(tmp_path):
    p = tmp_path / "odd.wav"
    sf.write(p, _tone(12345, 12345), 12345)
    with pytest.warns(AudioWarning) as rec:
        x, _ = audio.load_audio(p)
    msgs = [str(w.message) for w in rec]
    assert any("uncommon sample rate 12345 Hz" in m for m in msgs)
    assert any("resampled from 12345 Hz" in m for m in msgs)
    assert len(x) == 16000


def test_rate_below_8k_refused(tmp_path):
    p = tmp_path / "low.wav"
    sf.write(p, _tone(4000, 4000), 4000)
    with pytest.raises(FapkitError, match="4000 Hz is below 8000 Hz"):
        audio.load_audio(p)


def test_eight_bit_warns(tmp_path):
    p = tmp_path / "u8.wav"
    sf.write(p, _tone(8000), 16000, subtype="PCM_U8")
    with pytest.warns(AudioWarning, match="8-bit resolution"):
        audio.load_audio(p)


def test_not_audio(tmp_path):
    p = tmp_path / "x.wav"
    p.write_text("this is not a wave file\n")
    with pytest.raises(DecodeError, match=r"x\.wav: not an audio file"):
        audio.load_audio(p)


def test_empty_audio(tmp_path):
    p = tmp_path / "e.wav"
    sf.write(p, np.zeros(0, np.float32), 16000)
    with pytest.raises(DecodeError, match="holds no samples"):
        audio.load_audio(p)


def test_nan_samples():
    x = _tone(1000)
    x[17] = np.nan
    with pytest.raises(FapkitError, match="NaN or infinite .first at sample 17"):
        audio.check_samples(x)


def test_clipped_warns():
    x = np.clip(_tone(16000, amp=2.0), -1, 1)
    with pytest.warns(AudioWarning, match="clipped"):
        audio.check_samples(x)


def test_integer_and_2d_refused():
    with pytest.raises(FapkitError, match="expected float samples"):
        audio.check_samples(np.zeros(100, np.int16))
    with pytest.raises(FapkitError, match="expected mono"):
        audio.check_samples(np.zeros((100, 2), np.float32))
