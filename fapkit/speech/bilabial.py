"""A lip-closure and pause detector: P(lips shut for /p b m/) and P(pause), every 10 ms.

pocketsphinx's phone loop hears many real /m/ as /n/ and /b/ as /v/ or /dh/ (phones.py), and
the network's viseme head sees only 4 blocks of energy and LPC, so both miss closures a viewer
sees. This detector looks at what a closure sounds like over a longer span: 40 log-mel bands
(80 Hz - 5 kHz, 25 ms Hann windows every 10 ms) of the level-free spectral shape, minus a
running mean of the speech spectrum (the channel), and the level against a running peak; a
small dilated convolutional network (4 layers of 5 taps, dilations 1, 2, 4, 8) reads about
0.54 s of past and ``lookahead`` frames (60 ms) of future and gives three classes per frame:
other speech, /p b m/, pause. ``auto`` closes the lips where P(/p b m/) is high and makes a
pause of a run of frames where P(pause) is (``phonetic``).

The bands stop at 5 kHz, so band-limited game audio (what it was trained on, 11 kHz resampled)
and full-band recordings cover the same band, and the running mean takes out the microphone's
colour. Other voices still look less like its training speech: at its threshold it hears 46 %
of the /p b m/ of Drascula val but 13 % of those of the MFA recordings (model card). Everything
is sequential per frame, so how the audio is cut into chunks changes the probabilities only in
their last bits (1e-12).

The weights (``weights/bilabial.npz``) are made by ``tools/train_bilabial.py`` (torch, training
only) from forced-aligned real speech; inference here is numpy (one matrix product a layer).
``weights/bilabial_stream.npz`` is the network method's smaller one (20 ms frames, estimator.py).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..errors import FapkitError

#: Analysis: 16 kHz samples per hop (the default; a weight file may give its own, ``hop``) and
#: window, FFT length, mel bands and their range (Hz).
HOP, WIN, NFFT, NMEL = 160, 400, 512, 40
FMIN, FMAX = 80.0, 5000.0
#: Seconds per detector frame at the default hop; frame j is centred at (j * hop + WIN / 2) / 16000.
FRAME_S = HOP / 16000.0
#: Running spectral mean: frames within FLOOR_DB of the running peak count as speech; the mean
#: starts from the training speech's mean as COUNT0 frames' worth and then averages at most the
#: last TAU frames (an exponential memory of 1 s).
FLOOR_DB = 30.0
TAU = 100
COUNT0 = 20
#: Decay of the running peak, natural-log units of power per frame (1 dB per second).
PEAK_DECAY = 0.0023
#: Columns of the network's output: 0 other speech, 1 /p b m/, 2 pause.
BILABIAL, PAUSE = 1, 2

WEIGHTS = Path(__file__).with_name("weights") / "bilabial.npz"


def _hz_to_mel(f):
    return 2595.0 * np.log10(1.0 + f / 700.0)


def _mel_to_hz(m):
    return 700.0 * (10.0 ** (m / 2595.0) - 1.0)


@functools.lru_cache(maxsize=1)
def mel_bank() -> np.ndarray:
    """Triangular mel filters, float64 (NMEL, NFFT // 2 + 1)."""
    edges = _mel_to_hz(np.linspace(_hz_to_mel(FMIN), _hz_to_mel(FMAX), NMEL + 2))
    bins = np.fft.rfftfreq(NFFT, 1.0 / 16000.0)
    bank = np.zeros((NMEL, len(bins)))
    for i in range(NMEL):
        a, b, c = edges[i:i + 3]
        bank[i] = np.clip(np.minimum((bins - a) / (b - a), (c - bins) / (c - b)), 0.0, None)
    return bank


@functools.lru_cache(maxsize=1)
def _window() -> np.ndarray:
    return np.hanning(WIN)


def log_mel(frames: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Frames float (n, WIN) -> float64 (n, NMEL + 1): log mel energies and log power of the
    Hann-windowed frames; the FFT in ``dtype`` (float32: the streaming detector's, faster). The
    rest is float64 whatever ``dtype``: a matrix product's rounding depends on its number of rows,
    by about 1e-7 in float32 and 1e-14 in float64, and a threshold decision must not depend on
    how the audio was chunked."""
    if np.dtype(dtype) == np.float64:
        spec = np.abs(np.fft.rfft(frames * _window(), NFFT)) ** 2
    else:
        from scipy import fft
        z = fft.rfft(np.asarray(frames, dtype) * _window().astype(dtype), NFFT)
        spec = (z.real.astype(np.float64) ** 2 + z.imag.astype(np.float64) ** 2)
    lo, hi, bank = _mel_band()
    return np.concatenate([np.log(spec[:, lo:hi] @ bank + 1e-10),
                           np.log(spec.sum(axis=1) + 1e-10)[:, None]], axis=1)


@functools.lru_cache(maxsize=1)
def _mel_band() -> tuple:
    """The FFT bins the mel filters use (lo, hi) and the filters there, (hi - lo, NMEL)."""
    used = np.nonzero(mel_bank().sum(axis=0) > 0)[0]
    lo, hi = int(used[0]), int(used[-1]) + 1
    return lo, hi, np.ascontiguousarray(mel_bank()[:, lo:hi].T)


def n_frames(n_samples: int, hop: int = HOP) -> int:
    """Detector frames in ``n_samples`` of 16 kHz audio (whole windows only)."""
    return 0 if n_samples < WIN else 1 + (n_samples - WIN) // hop


def frames(x16: np.ndarray, hop: int = HOP) -> np.ndarray:
    """The whole windows of ``x16``, every ``hop`` samples: a view (n_frames, WIN)."""
    n = n_frames(len(x16), hop)
    if n == 0:
        return np.zeros((0, WIN), np.asarray(x16).dtype)
    return np.lib.stride_tricks.sliding_window_view(x16, WIN)[:n * hop:hop]


class Normaliser:
    """The running spectral-shape mean and level peak (module doc); state carries over feeds."""

    def __init__(self, prior: np.ndarray):
        self.mu = np.asarray(prior, np.float64).copy()
        self.count = COUNT0
        self.peak = None

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        """float (n, NMEL + 1) from ``log_mel`` -> the network's inputs, float64 (n, NMEL + 1).

        Per frame i (in order): peak = max(level, peak - PEAK_DECAY); a frame within FLOOR_DB of
        it counts as speech and moves the mean by (shape - mean) / min(count, TAU); the output
        is shape - mean and (level - peak) / 3. Vectorised: the peak is a running maximum, the
        mean a first-order recursion over the speech frames (scipy's lfilter once the count
        reaches TAU; the at most TAU - COUNT0 frames before that one by one)."""
        from scipy.signal import lfilter
        raw = np.asarray(raw, np.float64)
        n = len(raw)
        out = np.empty_like(raw)
        if n == 0:
            return out
        level = raw[:, -1]
        shape = raw[:, :-1] - level[:, None]
        i = np.arange(n)
        peak = np.maximum.accumulate(level + PEAK_DECAY * i) - PEAK_DECAY * i
        if self.peak is not None:
            peak = np.maximum(peak, self.peak - PEAK_DECAY * (i + 1))
        self.peak = peak[-1]
        speech = np.nonzero(level > peak - FLOOR_DB / (10.0 / np.log(10.0)))[0]
        before = self.mu
        means = np.empty((len(speech), shape.shape[1]))
        mu, count, k = self.mu.copy(), self.count, 0
        while k < len(speech) and count + 1 < TAU:
            count += 1
            mu = mu + (shape[speech[k]] - mu) / count
            means[k] = mu
            k += 1
        if k < len(speech):
            a = 1.0 / TAU
            means[k:] = lfilter([a], [1.0, a - 1.0], shape[speech[k:]], axis=0,
                                zi=((1.0 - a) * mu)[None, :])[0]
            count += len(speech) - k
            mu = means[-1].copy()
        self.mu, self.count = mu, count
        last = np.searchsorted(speech, i, side="right") - 1      # the speech frame in force
        held = np.where((last >= 0)[:, None], means[np.maximum(last, 0)] if len(speech) else 0.0,
                        before)
        out[:, :-1] = shape - held
        out[:, -1] = (level - peak) / 3.0
        return out


@functools.lru_cache(maxsize=4)
def load_weights(path=None) -> dict:
    """The detector's arrays (``tools/train_bilabial.py`` writes them)."""
    p = Path(path) if path is not None else WEIGHTS
    try:
        with np.load(p) as z:
            w = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise FapkitError(f"{p}: cannot read the bilabial detector's weights ({exc})") from exc
    layers = range(len(w.get("dilations", [])) + 1)
    need = {"prior", "dilations", "lookahead"} | {f"{k}{i}" for i in layers for k in "wb"}
    missing = sorted(need - set(w))
    if missing:
        raise FapkitError(f"{p}: not a bilabial detector weight file (missing {', '.join(missing)})")
    return w


class BilabialDetector:
    """Stream 16 kHz audio in, get P(/p b m/) per 10 ms frame out (module doc).

    ``feed`` returns the frames now final (their lookahead has arrived); ``flush`` the rest.
    Frame j is centred at ``(j * hop + WIN / 2) / 16000`` s (``frame_s`` = hop / 16000).
    """

    def __init__(self, weights=None):
        w = load_weights(weights)
        self.dilations = [int(d) for d in w["dilations"]]
        #: float32 weights ask for the float32 FFT (the streaming detector's); the network
        #: itself runs in float64 (see ``log_mel``)
        self.dtype = w["w0"].dtype
        self.layers = [(w[f"w{i}"].astype(np.float64), w[f"b{i}"].astype(np.float64))
                       for i in range(len(self.dilations) + 1)]
        # each layer's weights (out, in, taps) as one (taps * in, out) matrix, tap-major
        self._taps = [(np.ascontiguousarray(wt.transpose(2, 1, 0).reshape(-1, wt.shape[0])), b)
                      for wt, b in self.layers]
        self.lookahead = int(w["lookahead"])
        self.hop = int(w["hop"]) if "hop" in w else HOP
        self.frame_s = self.hop / 16000.0
        k = self.layers[0][0].shape[2]
        self.reach = (k - 1) * sum(self.dilations)          # receptive field - 1, in frames
        self.norm = Normaliser(w["prior"])
        self._samples = np.zeros(0, np.float64)              # not yet framed
        n_in = self.layers[0][0].shape[1]
        # each layer's input rows still needed by its next output ((taps - 1) * dilation of
        # them); the first layer's start with zeros before the audio (as trained)
        self._rows = [np.zeros((self.reach - self.lookahead, n_in))]
        self._rows += [np.zeros((0, wt.shape[0])) for wt, _ in self.layers[:-2]]
        self._n_out = 0
        self._done = False

    def _network(self, x: np.ndarray) -> np.ndarray:
        """New input rows (T, C) -> class probabilities of the frames now complete (k, 3).

        Dilated convolutions layer by layer, each on its kept rows plus the new ones, so a
        frame is computed once however the audio is chunked."""
        for i, ((wt, b), d) in enumerate(zip(self._taps[:-1], self.dilations)):
            x = np.concatenate([self._rows[i], x])
            k = len(wt) // x.shape[1]
            n = len(x) - (k - 1) * d
            if n <= 0:
                self._rows[i] = x
                return np.zeros((0, 3))
            self._rows[i] = x[n:]
            # the k taps side by side, one matrix product (faster than k small ones)
            x = np.maximum(np.concatenate([x[j * d:j * d + n] for j in range(k)], axis=1) @ wt
                           + b, 0.0)
        wt, b = self._taps[-1]
        z = x @ wt + b
        z -= z.max(axis=1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=1, keepdims=True)

    def _run(self, inputs: np.ndarray) -> tuple:
        p = self._network(inputs)
        j = np.arange(self._n_out, self._n_out + len(p))
        self._n_out += len(p)
        return (j * self.hop + WIN / 2) / 16000.0, p

    def feed(self, x16) -> tuple:
        """Push mono 16 kHz samples (float, full scale +-1); returns the frames now final:
        centre times (s) float64 (k,) and class probabilities float64 (k, 3) (columns
        ``BILABIAL``, ``PAUSE`` and other speech)."""
        if self._done:
            raise FapkitError("BilabialDetector: feed after flush; make a new detector")
        s = np.concatenate([self._samples, np.asarray(x16, np.float64).reshape(-1)])
        windows = frames(s, self.hop)
        if len(windows) == 0:
            self._samples = s
            return np.zeros(0), np.zeros((0, 3))
        raw = log_mel(windows, self.dtype)
        self._samples = s[len(windows) * self.hop:]
        return self._run(self.norm(raw))

    def flush(self) -> tuple:
        """End of input: the last ``lookahead`` frames (zeros after the end, as trained)."""
        if self._done:
            raise FapkitError("BilabialDetector: flush called twice")
        self._done = True
        return self._run(np.zeros((self.lookahead, self._rows[0].shape[1])))


def detect(x16, weights=None) -> tuple:
    """A whole 16 kHz recording: (frame centre times s (k,), class probabilities (k, 3))."""
    d = BilabialDetector(weights)
    a = d.feed(x16)
    b = d.flush()
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]])
