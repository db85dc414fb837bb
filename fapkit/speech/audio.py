"""Audio checks of the speech producer: mono at 16 kHz, a usable rate, no clipping.

The paper samples speech at 16 kHz (section 5), so every input is brought to that rate with the
polyphase resampler of ``fapkit.audio`` (which opens, mixes down and resamples for all of
fapkit); the streaming estimator uses the same resampler in chunks, which is what lets it match
the batch one bit for bit. This module adds what only the estimator needs: its analysis rate,
the lowest rate its features can use, and clipping warnings.

Everything tolerated is reported with an ``AudioWarning``; everything refused raises a
``FapkitError`` naming the file and what was expected.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..audio import audio_name, check_rate, mix_to_mono, open_audio, resample
from ..errors import ArgumentError, AudioWarning, DecodeError, FapkitError

#: The analysis rate of the estimator (paper section 5: "sampled with 16 kHz").
TARGET_RATE = 16000

#: Rates below this cannot carry the LPC envelope up to 4 kHz that the features describe.
MIN_RATE = 8000
#: Rates a recording device or codec commonly uses; others are accepted with a warning.
COMMON_RATES = (8000, 11025, 12000, 16000, 22050, 24000, 32000, 44100, 48000, 88200, 96000,
                176400, 192000)
#: A sample at or above this magnitude counts as clipped.
CLIP_LEVEL = 0.999
#: Warn about clipping when more than this fraction of samples are clipped.
CLIP_FRACTION = 1e-3


def load_audio(source, *, target_rate: int = TARGET_RATE) -> tuple:
    """Read an audio file and return it mono at ``target_rate``.

    Parameters
    ----------
    source : str, os.PathLike or binary file object
        Any format libsndfile reads (WAV, FLAC, OGG/Vorbis, AIFF, ...), or a container PyAV
        reads (``fapkit.audio.open_audio``).
    target_rate : int
        Output rate in Hz (default 16000, the paper's rate).

    Returns
    -------
    samples : ndarray, float32 (n,)
        Mono signal in [-1, 1] (full scale) at ``target_rate``.
    rate : int
        ``target_rate``.

    Raises
    ------
    DecodeError
        The file is not audio fapkit can read, or holds no samples.
    FapkitError
        NaN/inf samples, or a rate below 8 kHz.

    Warns
    -----
    AudioWarning
        Several channels mixed to mono, 8-bit samples, an uncommon rate, resampling done,
        clipping found.
    """
    name = audio_name(source)
    with open_speech(source) as f:
        rate = f.samplerate
        data = f.read(dtype="float32", always_2d=True)
    mono = mix_to_mono(data, source=name)
    samples = check_samples(mono, source=name)
    rate = check_speech_rate(rate, source=name)
    return resample(samples, rate, target_rate, source=name), target_rate


def open_speech(source):
    """Open a speech recording (``fapkit.audio.open_audio``) and check it holds samples.

    Raises DecodeError when it is not audio fapkit can read or holds no samples; warns
    (AudioWarning) when the samples have only 8-bit resolution. The caller closes the file
    (it is a context manager).
    """
    name = audio_name(source)
    f = open_audio(source)
    if f.frames == 0:
        f.close()
        raise DecodeError("audio holds no samples", source=name)
    if f.subtype in ("PCM_S8", "PCM_U8", "ULAW", "ALAW"):
        warnings.warn(f"{name}: {f.subtype} audio has 8-bit resolution; LPC features of quiet "
                      "passages will be noisy", AudioWarning, stacklevel=3)
    return f


def check_samples(samples, *, source="<audio>", clip_warning: bool = True, offset: int = 0,
                  rate=None) -> np.ndarray:
    """Validate a mono signal: finite, non-empty; warn when clipped or beyond full scale.

    Parameters
    ----------
    samples : array_like, float (n,)
        Full scale is +-1.
    clip_warning : bool
        Warn about clipping / samples beyond full scale here (the streaming estimator passes
        False and warns once for the whole stream, see ``ClipCounter``).
    offset : int
        Index of ``samples[0]`` in the whole signal (a block read from a file), so that a
        message names the sample of the file, not of the block.
    rate : int, optional
        Sample rate in Hz; the message then gives the time as well.

    Returns
    -------
    ndarray, float32 (n,)
    """
    x = np.asarray(samples)
    if x.ndim != 1:
        raise ArgumentError(f"{source}: expected mono samples of shape (n,), got {x.shape}; mix "
                          "channels first (fapkit.audio.mix_to_mono)")
    if x.dtype.kind in "iu":
        raise ArgumentError(f"{source}: expected float samples in [-1, 1], got {x.dtype}; divide "
                          "integer PCM by its full scale first")
    x = x.astype(np.float32, copy=False)
    if len(x) == 0:
        raise DecodeError("audio holds no samples", source=source)
    peak = float(np.max(np.abs(x)))
    if np.isfinite(peak) and peak < CLIP_LEVEL:    # the common case, one pass
        return x
    bad = ~np.isfinite(x)
    if bad.any():
        first = int(offset) + int(np.argmax(bad))
        when = f", {first / rate:.3f} s" if rate else ""
        what = "samples are" if bad.sum() > 1 else "sample is"
        raise FapkitError(f"{source}: {int(bad.sum())} {what} NaN or infinite (first at "
                          f"sample {first}{when}); expected finite samples")
    if clip_warning:
        c = ClipCounter(source)
        c.add(x, peak)
        c.report(stacklevel=4)
    return x


class ClipCounter:
    """Counts clipped samples over a stream and warns once (AudioWarning) when more than
    ``CLIP_FRACTION`` of them are at full scale, or when samples go beyond full scale."""

    def __init__(self, source="<audio>"):
        self.source, self.n, self.clipped, self.peak, self.done = source, 0, 0, 0.0, False

    def add(self, x: np.ndarray, peak: float | None = None) -> None:
        peak = float(np.max(np.abs(x))) if peak is None and len(x) else (peak or 0.0)
        self.n += len(x)
        if peak >= CLIP_LEVEL:
            self.clipped += int(np.count_nonzero(np.abs(x) >= CLIP_LEVEL))
        self.peak = max(self.peak, peak)

    def report(self, stacklevel: int = 3) -> None:
        if self.done or self.n == 0:
            return
        frac = self.clipped / self.n
        if frac > CLIP_FRACTION:
            warnings.warn(f"{self.source}: {100 * frac:.2f}% of samples are at full scale "
                          "(clipped); the energy and LPC features will be distorted",
                          AudioWarning, stacklevel=stacklevel)
            self.done = True
        if self.peak > 1.0:
            warnings.warn(f"{self.source}: samples reach {self.peak:.3g}, beyond full scale 1.0; "
                          "used as they are", AudioWarning, stacklevel=stacklevel)
            self.done = True


def check_speech_fps(fps, *, source=None) -> float:
    """The estimator's frame rate as a float, or ``ArgumentError`` (one line) outside
    ``fapkit.rates.FRAME_RATES["speech"]``: one block is 1/fps s of 16 kHz audio, so a high
    rate leaves blocks of a few samples (or none), a low one blocks spanning several phonemes."""
    from ..rates import check_frame_rate
    return check_frame_rate("speech", fps, source)


def check_speech_rate(rate, *, source="<audio>") -> int:
    """Refuse rates below 8 kHz or non-integer rates; warn about uncommon ones. Returns int Hz."""
    rate = check_rate(rate, source=source)
    if rate < MIN_RATE:
        raise FapkitError(f"{source}: sample rate {rate} Hz is below {MIN_RATE} Hz; the "
                          "estimator's LPC features need at least telephone bandwidth")
    if rate not in COMMON_RATES:
        warnings.warn(f"{source}: uncommon sample rate {rate} Hz; resampled to {TARGET_RATE} Hz",
                      AudioWarning, stacklevel=3)
    return rate
