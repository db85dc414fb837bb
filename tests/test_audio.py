"""Opening audio (soundfile, PyAV fallback), block reading, mixdown, resampling (fapkit/audio.py)."""
from fractions import Fraction

import numpy as np
import pytest
import soundfile as sf
from scipy import signal

from fapkit import audio
from fapkit.errors import AudioWarning, DecodeError, FapkitError


def _tone(n, rate=16000, f=220.0, amp=0.3):
    return (amp * np.sin(2 * np.pi * f * np.arange(n) / rate)).astype(np.float32)


@pytest.mark.parametrize("rate", [8000, 11025, 22050, 32000, 44100, 48000])
def test_stream_resampler_matches_resample_poly_any_chunking(rate):
    rng = np.random.default_rng(rate)
    x = rng.standard_normal(20000).astype(np.float32)
    fr = Fraction(16000, rate)
    ref = signal.resample_poly(x.astype(np.float64), fr.numerator, fr.denominator)
    r = audio.StreamResampler(rate, 16000)
    whole = np.concatenate([r.feed(x), r.flush()])
    assert len(whole) == len(ref)
    assert np.max(np.abs(whole - ref)) < 1e-5
    r2 = audio.StreamResampler(rate, 16000)
    parts, i = [], 0
    while i < len(x):
        k = int(rng.integers(1, 2500))
        parts.append(r2.feed(x[i:i + k]))
        i += k
    parts.append(r2.flush())
    assert np.array_equal(np.concatenate(parts), whole)


def test_passthrough_at_16k():
    r = audio.StreamResampler(16000, 16000)
    x = _tone(1000)
    assert np.array_equal(r.feed(x), x) and len(r.flush()) == 0


def test_resample_warns_and_refuses_fractional_rates():
    with pytest.warns(AudioWarning, match="resampled from 32000 Hz to 16000 Hz"):
        assert len(audio.resample(_tone(3200, 32000), 32000, 16000)) == 1600
    with pytest.raises(FapkitError, match="positive whole number of Hz, got 22050.5"):
        audio.resample(_tone(100), 22050.5, 16000)


def test_mix_to_mono_averages_and_warns():
    x = np.stack([np.ones(10, np.float32), np.zeros(10, np.float32)], axis=1)
    with pytest.warns(AudioWarning, match="2 channels mixed down to mono"):
        assert np.allclose(audio.mix_to_mono(x), 0.5)


@pytest.mark.parametrize("what, match", [("missing", "nope.wav: no such audio file"),
                                         ("folder", "d: is a folder, not an audio file"),
                                         ("text", r"x\.wav: not an audio file libsndfile can read")])
def test_open_audio_errors_name_the_file(tmp_path, what, match):
    if what == "missing":
        p = tmp_path / "nope.wav"
    elif what == "folder":
        p = tmp_path / "d"
        p.mkdir()
    else:
        p = tmp_path / "x.wav"
        p.write_text("not audio\n")
    with pytest.raises(DecodeError, match=match):
        audio.open_audio(p)


def test_open_audio_falls_back_to_pyav_for_containers(tmp_path):
    av = pytest.importorskip("av")
    p = tmp_path / "speech.m4a"
    rate = 16000
    x = _tone(rate, rate)
    with av.open(str(p), "w", format="ipod") as c:
        s = c.add_stream("aac", rate=rate, layout="mono")
        frame = av.AudioFrame.from_ndarray(x.reshape(1, -1), format="flt", layout="mono")
        frame.sample_rate, frame.pts = rate, 0
        for packet in s.encode(frame):
            c.mux(packet)
        for packet in s.encode(None):
            c.mux(packet)
    with pytest.raises(sf.LibsndfileError):
        sf.SoundFile(str(p))
    with audio.open_audio(p) as f:
        assert f.samplerate == rate and f.channels == 1
        y = f.read(dtype="float32", always_2d=True)
    assert y.shape[1] == 1 and abs(len(y) - rate) <= 2048      # AAC priming and padding
    # the tone survives the codec: same energy within a few percent
    assert abs(np.sqrt(np.mean(y ** 2)) - np.sqrt(np.mean(x ** 2))) < 0.02


def test_audio_source_reads_a_file_in_blocks_from_a_start(tmp_path):
    p = tmp_path / "s.wav"
    sf.write(p, np.stack([_tone(1600), -_tone(1600)], axis=1), 16000, subtype="FLOAT")
    src = audio.AudioSource(p, start_s=0.05)
    assert (src.sample_rate, src.channels, src.frames) == (16000, 2, 800)
    a, b = src.read(500), src.read(500)
    assert a.shape == (500, 2) and b.shape == (300, 2)
    assert np.array_equal(a[:, 0], _tone(1600)[800:1300])
    src.close()
