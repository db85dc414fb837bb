"""Audio input for the speech producer: load any common file, mix to mono, resample to 16 kHz.

The paper samples speech at 16 kHz (section 5), so every input is brought to that rate with a
polyphase resampler. ``StreamResampler`` does the same in chunks and gives, for any chunking,
exactly the samples the one-shot ``resample`` gives (both are the same code), which is what lets
the streaming estimator match the batch one bit for bit.

Everything tolerated is reported with an ``AudioWarning``; everything refused raises a
``FapkitError`` naming the file and what was expected.
"""
from __future__ import annotations

import os
import warnings
from fractions import Fraction

import numpy as np

from ..errors import AudioWarning, DecodeError, FapkitError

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


def _name(source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    return str(getattr(source, "name", "<audio>"))


def load_audio(source, *, target_rate: int = TARGET_RATE) -> tuple:
    """Read an audio file and return it mono at ``target_rate``.

    Parameters
    ----------
    source : str, os.PathLike or binary file object
        Any format libsndfile reads (WAV, FLAC, OGG/Vorbis, AIFF, ...).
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
        The file is not audio libsndfile can read, or holds no samples.
    FapkitError
        NaN/inf samples, or a rate below 8 kHz.

    Warns
    -----
    AudioWarning
        Several channels mixed to mono, 8-bit samples, an uncommon rate, resampling done,
        clipping found.
    """
    name = _name(source)
    with open_audio(source) as f:
        rate = f.samplerate
        data = f.read(dtype="float32", always_2d=True)
    mono = mix_to_mono(data, source=name)
    samples = check_samples(mono, source=name)
    return resample(samples, rate, target_rate, source=name), target_rate


def open_audio(source):
    """Open an audio file for reading (block by block or whole): a ``soundfile.SoundFile``.

    Raises DecodeError when libsndfile cannot read it or it holds no samples; warns
    (AudioWarning) when the samples have only 8-bit resolution. The caller closes the file
    (it is a context manager).
    """
    import soundfile as sf

    name = _name(source)
    try:
        f = sf.SoundFile(source)
    except (sf.LibsndfileError, RuntimeError, TypeError) as exc:
        raise DecodeError(f"not an audio file libsndfile can read ({exc}); expected WAV, FLAC, "
                          "OGG or another libsndfile format", source=name) from None
    if f.frames == 0:
        f.close()
        raise DecodeError("audio holds no samples", source=name)
    if f.subtype in ("PCM_S8", "PCM_U8", "ULAW", "ALAW"):
        warnings.warn(f"{name}: {f.subtype} audio has 8-bit resolution; LPC features of quiet "
                      "passages will be noisy", AudioWarning, stacklevel=3)
    return f


def mix_to_mono(data, *, source="<audio>") -> np.ndarray:
    """Average the channels of (n, channels) float samples; warns when there is more than one.

    Returns float32 (n,).
    """
    data = np.asarray(data, dtype=np.float32)
    if data.ndim == 1:
        return data
    if data.ndim != 2:
        raise FapkitError(f"{source}: audio must be (n,) or (n, channels), got shape {data.shape}")
    if data.shape[1] > 1:
        warnings.warn(f"{source}: {data.shape[1]} channels mixed down to mono by averaging",
                      AudioWarning, stacklevel=3)
        return data.mean(axis=1, dtype=np.float32)
    return data[:, 0]


def check_samples(samples, *, source="<audio>", clip_warning: bool = True) -> np.ndarray:
    """Validate a mono signal: finite, non-empty; warn when clipped or beyond full scale.

    Parameters
    ----------
    samples : array_like, float (n,)
        Full scale is +-1.
    clip_warning : bool
        Warn about clipping / samples beyond full scale here (the streaming estimator passes
        False and warns once for the whole stream, see ``ClipCounter``).

    Returns
    -------
    ndarray, float32 (n,)
    """
    x = np.asarray(samples)
    if x.ndim != 1:
        raise FapkitError(f"{source}: expected mono samples of shape (n,), got {x.shape}; mix "
                          "channels first (fapkit.speech.audio.mix_to_mono)")
    if x.dtype.kind in "iu":
        raise FapkitError(f"{source}: expected float samples in [-1, 1], got {x.dtype}; divide "
                          "integer PCM by its full scale first")
    x = x.astype(np.float32, copy=False)
    if len(x) == 0:
        raise DecodeError("audio holds no samples", source=source)
    peak = float(np.max(np.abs(x)))
    if np.isfinite(peak) and peak < CLIP_LEVEL:    # the common case, one pass
        return x
    bad = ~np.isfinite(x)
    if bad.any():
        first = int(np.argmax(bad))
        raise FapkitError(f"{source}: {int(bad.sum())} samples are NaN or infinite (first at "
                          f"sample {first}); expected finite samples")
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


def check_rate(rate, *, source="<audio>") -> int:
    """Refuse rates below 8 kHz or non-integer rates; warn about uncommon ones. Returns int Hz."""
    if not float(rate).is_integer() or rate <= 0:
        raise FapkitError(f"{source}: sample rate must be a positive whole number of Hz, got {rate}")
    rate = int(rate)
    if rate < MIN_RATE:
        raise FapkitError(f"{source}: sample rate {rate} Hz is below {MIN_RATE} Hz; the "
                          "estimator's LPC features need at least telephone bandwidth")
    if rate not in COMMON_RATES:
        warnings.warn(f"{source}: uncommon sample rate {rate} Hz; resampled to {TARGET_RATE} Hz",
                      AudioWarning, stacklevel=3)
    return rate


class StreamResampler:
    """Polyphase rational resampler that can be fed in chunks of any size.

    The filter is scipy's ``resample_poly`` default design (a Kaiser-windowed sinc, beta 5,
    10 zero crossings per side of the slower rate), applied as
    ``y[j] = sum_n x[n] h[j * down + D - n * up]`` with ``D = (len(h) - 1) // 2``, so the output
    is centred like ``resample_poly``. Output ``j`` is produced as soon as every input it needs
    has arrived; ``flush`` pads with zeros to the end. Any chunking gives identical output.

    Parameters
    ----------
    rate_in, rate_out : int
        Input and output rates in Hz.
    """

    def __init__(self, rate_in: int, rate_out: int = TARGET_RATE):
        from scipy import signal

        frac = Fraction(int(rate_out), int(rate_in))
        self.up, self.down = frac.numerator, frac.denominator
        self.passthrough = self.up == self.down == 1
        if not self.passthrough:
            max_rate = max(self.up, self.down)
            half_len = 10 * max_rate
            self.h = (signal.firwin(2 * half_len + 1, 1.0 / max_rate, window=("kaiser", 5.0))
                      * self.up).astype(np.float64)
            self.delay = (len(self.h) - 1) // 2
        self._buf = np.zeros(0, np.float64)   # input samples from global index _buf_start on
        self._buf_start = 0
        self._n_in = 0       # input samples received
        self._n_out = 0      # output samples produced

    def _n_ready(self, n_in_avail: int) -> int:
        # Output j needs inputs up to floor((j*down + D) / up) < n_in_avail.
        return max(0, -(-(n_in_avail * self.up - self.delay) // self.down))

    def _produce(self, j1: int) -> np.ndarray:
        from scipy import signal

        j0 = self._n_out
        if j1 <= j0:
            return np.zeros(0, np.float32)
        L = len(self.h)
        # Inputs that feed outputs j0..j1-1.
        n_lo = -(-(j0 * self.down + self.delay - (L - 1)) // self.up)
        n_hi = (j1 - 1) * self.down + self.delay
        n_hi = n_hi // self.up + 1
        # Choose a slice start n_s <= n_lo with (D - n_s * up) divisible by down, so upfirdn's
        # output grid lands on ours: output m of the slice is global output j = m + offset.
        inv_up = pow(self.up, -1, self.down) if self.down > 1 else 0
        r = (self.delay * inv_up) % self.down if self.down > 1 else 0
        n_s = n_lo - ((n_lo - r) % self.down)
        offset = (self.delay - n_s * self.up) // self.down
        x = self._slice(n_s, n_hi)
        y = signal.upfirdn(self.h, x, self.up, self.down)
        # Slice output m sits at upsampled position m*down + n_s*up = j*down + D, so m = j + offset.
        m0 = j0 + offset
        out = y[m0:m0 + (j1 - j0)]
        if len(out) < j1 - j0:  # zero tail beyond the slice (only at flush)
            out = np.concatenate([out, np.zeros(j1 - j0 - len(out))])
        self._n_out = j1
        # Drop input no longer needed by the next output.
        keep_from = -(-(j1 * self.down + self.delay - (L - 1)) // self.up) - self.down
        if keep_from > self._buf_start:
            cut = min(keep_from - self._buf_start, len(self._buf))
            self._buf = self._buf[cut:]
            self._buf_start += cut
        return out.astype(np.float32)

    def _slice(self, a: int, b: int) -> np.ndarray:
        """Global input samples [a, b), zeros outside what was received."""
        out = np.zeros(b - a, np.float64)
        lo, hi = max(a, self._buf_start), min(b, self._buf_start + len(self._buf))
        if hi > lo:
            out[lo - a:hi - a] = self._buf[lo - self._buf_start:hi - self._buf_start]
        return out

    def feed(self, x) -> np.ndarray:
        """Push input samples float (n,); return the output samples now complete, float32."""
        x = np.asarray(x, dtype=np.float32)
        if self.passthrough:
            self._n_in += len(x)
            self._n_out += len(x)
            return x
        self._buf = np.concatenate([self._buf, x.astype(np.float64)])
        self._n_in += len(x)
        return self._produce(self._n_ready(self._n_in))

    def flush(self) -> np.ndarray:
        """Produce the remaining outputs (``ceil(n_in * up / down)`` in total), float32."""
        if self.passthrough:
            return np.zeros(0, np.float32)
        total = -(-self._n_in * self.up // self.down)
        return self._produce(total)


def resample(samples, rate_in, rate_out: int = TARGET_RATE, *, source="<audio>") -> np.ndarray:
    """Resample float (n,) from ``rate_in`` to ``rate_out`` Hz (polyphase; see StreamResampler).

    Warns (AudioWarning) when resampling is done; returns float32 (ceil(n * out / in),).
    """
    rate_in = check_rate(rate_in, source=source)
    if rate_in == rate_out:
        return np.asarray(samples, dtype=np.float32)
    warnings.warn(f"{source}: resampled from {rate_in} Hz to {rate_out} Hz", AudioWarning,
                  stacklevel=2)
    r = StreamResampler(rate_in, rate_out)
    return np.concatenate([r.feed(samples), r.flush()])
