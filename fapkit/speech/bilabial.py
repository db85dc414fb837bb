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
is sequential per frame, so the probabilities do not depend on how the audio is cut into chunks.

The weights (``weights/bilabial.npz``) are made by ``tools/train_bilabial.py`` (torch, training
only) from forced-aligned real speech; inference here is numpy (five matrix products a layer).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..errors import FapkitError

#: Analysis: 16 kHz samples per hop and window, FFT length, mel bands and their range (Hz).
HOP, WIN, NFFT, NMEL = 160, 400, 512, 40
FMIN, FMAX = 80.0, 5000.0
#: Seconds per detector frame, and the centre of frame j: (j * HOP + WIN / 2) / 16000.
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


def log_mel(frames: np.ndarray) -> np.ndarray:
    """Windowed frames float (n, WIN) -> float64 (n, NMEL + 1): log mel energies and log power."""
    spec = np.abs(np.fft.rfft(frames * np.hanning(WIN), NFFT)) ** 2
    return np.concatenate([np.log(spec @ mel_bank().T + 1e-10),
                           np.log(spec.sum(axis=1) + 1e-10)[:, None]], axis=1)


def n_frames(n_samples: int) -> int:
    """Detector frames in ``n_samples`` of 16 kHz audio (whole windows only)."""
    return 0 if n_samples < WIN else 1 + (n_samples - WIN) // HOP


class Normaliser:
    """The running spectral-shape mean and level peak (module doc); state carries over feeds."""

    def __init__(self, prior: np.ndarray):
        self.mu = np.asarray(prior, np.float64).copy()
        self.count = COUNT0
        self.peak = None

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        """float (n, NMEL + 1) from ``log_mel`` -> the network's inputs, float64 (n, NMEL + 1)."""
        out = np.empty_like(raw, dtype=np.float64)
        floor = FLOOR_DB / (10.0 / np.log(10.0))
        for i in range(len(raw)):
            level = raw[i, -1]
            shape = raw[i, :-1] - level
            self.peak = level if self.peak is None else max(level, self.peak - PEAK_DECAY)
            if level > self.peak - floor:
                self.count += 1
                self.mu += (shape - self.mu) / min(self.count, TAU)
            out[i, :-1] = shape - self.mu
            out[i, -1] = (level - self.peak) / 3.0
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
    Frame j is centred at ``(j * HOP + WIN / 2) / 16000`` s.
    """

    def __init__(self, weights=None):
        w = load_weights(weights)
        self.dilations = [int(d) for d in w["dilations"]]
        self.layers = [(w[f"w{i}"], w[f"b{i}"]) for i in range(len(self.dilations) + 1)]
        self.lookahead = int(w["lookahead"])
        k = self.layers[0][0].shape[2]
        self.reach = (k - 1) * sum(self.dilations)          # receptive field - 1, in frames
        self.norm = Normaliser(w["prior"])
        self._samples = np.zeros(0, np.float64)              # not yet framed
        n_in = self.layers[0][0].shape[1]
        # inputs from the next output's first tap on; zeros before the start (as trained)
        self._hist = np.zeros((self.reach - self.lookahead, n_in))
        self._n_out = 0
        self._done = False

    def _network(self, x: np.ndarray) -> np.ndarray:
        """Valid dilated convolutions over inputs (T, C) -> class probabilities (T - reach, 3)."""
        for (wt, b), d in zip(self.layers[:-1], self.dilations):
            k = wt.shape[2]
            n = len(x) - (k - 1) * d
            y = np.broadcast_to(b, (n, len(b))).copy()
            for j in range(k):
                y += x[j * d:j * d + n] @ wt[:, :, j].T
            x = np.maximum(y, 0.0)
        wt, b = self.layers[-1]
        z = x @ wt[:, :, 0].T + b
        z -= z.max(axis=1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=1, keepdims=True)

    def _run(self, inputs: np.ndarray) -> tuple:
        self._hist = np.concatenate([self._hist, inputs])
        if len(self._hist) <= self.reach:
            return np.zeros(0), np.zeros((0, 3))
        p = self._network(self._hist)
        self._hist = self._hist[-self.reach:]
        j = np.arange(self._n_out, self._n_out + len(p))
        self._n_out += len(p)
        return (j * HOP + WIN / 2) / 16000.0, p

    def feed(self, x16) -> tuple:
        """Push mono 16 kHz samples (float, full scale +-1); returns the frames now final:
        centre times (s) float64 (k,) and class probabilities float64 (k, 3) (columns
        ``BILABIAL``, ``PAUSE`` and other speech)."""
        if self._done:
            raise FapkitError("BilabialDetector: feed after flush; make a new detector")
        s = np.concatenate([self._samples, np.asarray(x16, np.float64).reshape(-1)])
        n = n_frames(len(s))
        if n == 0:
            self._samples = s
            return np.zeros(0), np.zeros((0, 3))
        idx = np.arange(WIN)[None, :] + HOP * np.arange(n)[:, None]
        raw = log_mel(s[idx])
        self._samples = s[n * HOP:]
        return self._run(self.norm(raw))

    def flush(self) -> tuple:
        """End of input: the last ``lookahead`` frames (zeros after the end, as trained)."""
        if self._done:
            raise FapkitError("BilabialDetector: flush called twice")
        self._done = True
        return self._run(np.zeros((self.lookahead, self._hist.shape[1])))


def detect(x16) -> tuple:
    """A whole 16 kHz recording: (frame centre times s (k,), class probabilities (k, 3))."""
    d = BilabialDetector()
    a = d.feed(x16)
    b = d.flush()
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]])
