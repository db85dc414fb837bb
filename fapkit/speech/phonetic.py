"""The phonetic speech estimator: phones (recognised, or aligned to a transcript) -> FAPs.

Pipeline (``PhoneticToFap``, streaming; ``phonetic_to_fap`` one shot):

1. Audio at 16 kHz (``audio``: mixed to mono, polyphase-resampled) is cut into stretches at
   pauses (``PauseCutter``): at the quietest 250 ms between ``MIN_STRETCH_S`` and
   ``MAX_STRETCH_S`` into the buffer, so pocketsphinx never sees more than ``MAX_STRETCH_S``
   at a time and memory stays flat in the file's length.
2. Each stretch becomes phone segments (phones.py): recognised by pocketsphinx without a
   transcript (``METHOD``), or force-aligned to the transcript's words when ``text`` is given
   (``TranscriptAligner``; words missing from the dictionary are spelled by ``lts``; when the
   words do not fit a stretch an ``AlignmentWarning`` names its time span and what recognition
   heard there, and recognition gives that stretch's phones).
   A stretch under steady noise is cleaned by spectral subtraction before it is decoded
   (denoise.py); the pause gate below and the times use the audio as it is.
3. Pauses: pocketsphinx's silences and fillers, plus an energy gate (``EnergyGate``): every
   run of at least ``GATE_MIN_PAUSE_S`` whose 10 ms energy is within ``GATE_FLOOR_DB`` of the
   noise floor (or ``GATE_RELATIVE_DB`` under the speech peak) is silence whatever the
   recogniser heard there (breaths, room noise, hum), so the mouth is neutral in it.
4. Phones -> visemes -> FAPs with the same table and coarticulation as the training targets
   (visemes.viseme_trajectories: FAPs 3, 6, 7, 12, 13; visemes.lip_trajectories: the lip FAPs
   ``visemes.LIP_FAPS``, /p b m/ closed against the jaw; visemes.fap1_from_segments: FAP 1),
   at the centre of each block of 1/fps s as the network's frames (features.block_boundaries).

Method choice (``METHOD``): measured by tools/compare_phonetic.py on real speech (see there and
the README's "Speech to FAP" section for the figures).
"""
from __future__ import annotations

import sys
import warnings

import numpy as np

from .. import spec
from ..errors import AlignmentWarning, ArgumentError, AudioWarning, FapkitError, TranscriptError
from ..stream import FapSequence, normalization_scale
from . import audio, autojaw, bilabial, features, network as _network, phones as _phones
from . import visemes as vis
from .denoise import NoiseSuppressor

#: Phone recognition without a transcript (phones.Recogniser methods): "allphone" (the phone
#: loop) measured better than "words" (word recognition + alignment) on real speech, and ~3x
#: faster (tools/compare_phonetic.py).
METHOD = "allphone"

#: Stretches handed to pocketsphinx (s): cut at the quietest point between these lengths.
MIN_STRETCH_S = 4.0
MAX_STRETCH_S = 16.0
#: Length (s) of the quiet window the cutter looks for.
CUT_WINDOW_S = 0.25

#: Energy gate (10 ms frames): a frame is quiet when its energy is below
#: max(noise floor + GATE_FLOOR_DB, speech peak - GATE_RELATIVE_DB, GATE_ABSOLUTE_DB).
GATE_FLOOR_DB = 6.0
GATE_RELATIVE_DB = 40.0
GATE_ABSOLUTE_DB = -75.0
#: Quiet runs at least this long are pauses (s); shorter dips are stops and weak consonants.
GATE_MIN_PAUSE_S = 0.25
#: Percentile of a stretch's frame energies taken as its noise floor, and of its speech peak.
FLOOR_PERCENTILE = 5.0
PEAK_PERCENTILE = 99.0

#: Transcripts: one alignment of the whole file up to this length (s); longer files are
#: aligned stretch by stretch, the text split by where word recognition hears it.
ALIGN_WHOLE_S = 40.0

#: Coarticulation reach (s): segments further from a frame do not move it (visemes.py
#: ``reach``), so frames computed stretch by stretch equal those of one call on the whole.
REACH_S = 0.5
#: Frames are emitted once the audio this far (s) after them is decoded (> REACH_S).
HORIZON_S = REACH_S + 0.05

# ``auto`` without a transcript runs the network on the same audio: open_jaw is a linear
# combination of both methods' frames where the phonetic jaw is open (``autojaw``; pauses and
# /p b m/ keep the phonetic jaw), fitted on Drascula train: val open_jaw r 0.827 (the fixed
# 0.4 network + 0.6 phonetic blend it replaces) -> 0.840.

#: ``auto`` also closes the lips (against the jaw, as on a /p b m/: ``network_closure``) on the
#: frames where the network's viseme head gives PP at least this probability: the recogniser
#: and the viseme head miss different bilabials. open_jaw is not touched. Chosen on Drascula
#: train / val (tools/eval_speech.py measures: /p b m/ closed, lips closed at other phones):
#: off 78.8 / 84.8 %, 22.4 / 22.4 %; 0.3: 79.5 / 85.9 %, 22.4 / 22.5 %; **0.2: 82.6 / 89.1 %,
#: 23.8 / 23.9 %**; 0.15: 85.1 / 90.2 %, 25.9 / 25.4 %; 0.1: 88.8 / 91.3 %, 30.8 / 31.3 %. Rule:
#: the lowest value whose step from the one before gains at least 1.5 points of /p b m/ per
#: point of closures elsewhere on both (0.2 -> 0.15: 1.2 and 0.7).
NETWORK_PP_PROBABILITY = 0.2

#: ``auto`` closes the lips the same way where the lip-closure detector (``bilabial.py``: its own
#: network on 0.6 s of log-mel spectra, trained on Drascula train) gives /p b m/ at least this
#: probability in a 10 ms frame. It hears closures the recogniser turns into n, v, th or
#: silence. Chosen on Drascula val and its six condition copies (reverb, Opus, hum, MP3, noise
#: -26 dBFS, -40 dBFS; mean of the seven, tools/eval_speech.py measures: /p b m/ closed / lips
#: closed at other phones; open_jaw and pauses do not move): off 78.0 / 25.3 %, 0.7: 80.6 /
#: 25.9 %, **0.6: 82.0 / 26.6 %**, 0.5: 83.4 / 27.6 %, 0.4: 85.4 / 29.1 %, 0.3: 86.3 / 31.3 %.
#: Rule as for NETWORK_PP_PROBABILITY: the lowest value whose step gains at least 1.5 points of
#: /p b m/ per point of closures elsewhere (0.7 -> 0.6: 2.0; 0.6 -> 0.5: 1.4). Without the
#: network's PP closures the detector gives the same curve (0.5: 82.0 / 26.7 %).
DETECTOR_PROBABILITY = 0.6

#: ... and ``auto`` makes a pause (``sil``, as the energy gate's) of every run of at least
#: DETECTOR_MIN_PAUSE_S where the detector's P(pause) reaches DETECTOR_PAUSE_PROBABILITY: it
#: was trained to call the reverberation tails, room noise and codec noise of real recording
#: conditions pause, which the energy gate cannot tell from quiet speech. Chosen on the same
#: seven sets (open_jaw r / pause frames near neutral / speech frames open / /p b m/ closed /
#: lips closed elsewhere): off 0.795 / 94.0 / 88.3 / 82.0 / 26.6 %; 0.9, 100 ms: 0.796 / 94.8
#: / 88.2 %; 0.7, 100 ms: 0.799 / 95.6 / 88.0 %; **0.5, 100 ms: 0.802 / 96.4 / 87.5 / 83.1 /
#: 27.0 %**; 0.4, 100 ms: 0.802 / 96.7 / 87.2 %; 0.3, 100 ms: 0.802 / 97.0 / 86.5 %; 0.5 with
#: 50 / 150 / 250 ms: 96.5 / 96.1 / 95.2 % of pauses. Rule: the most pause frames with speech
#: frames open down by at most 1 point (0.4: 1.1).
DETECTOR_PAUSE_PROBABILITY = 0.5
DETECTOR_MIN_PAUSE_S = 0.1

#: FAPs the estimator writes (besides FAP 1): the paper's five and the lip FAPs.
MOUTH_FAPS = (3, 6, 7, 12, 13)
OUTPUT_FAPS = MOUTH_FAPS + vis.LIP_FAPS

_FRAME = audio.TARGET_RATE // _phones.FRAME_RATE          # 160 samples: pocketsphinx's 10 ms


def frame_energy_db(x16: np.ndarray) -> np.ndarray:
    """Mean-square energy in dB re full scale per 10 ms frame, float64 (n // 160,)."""
    x = np.asarray(x16, np.float64)
    n = len(x) // _FRAME
    if n == 0:
        return np.zeros(0)
    e = np.mean(x[:n * _FRAME].reshape(n, _FRAME) ** 2, axis=1)
    return 10.0 * np.log10(e + 1e-12)


class EnergyGate:
    """Pauses from the energy: quiet runs of >= ``GATE_MIN_PAUSE_S`` (module doc, step 3).

    The noise floor and the speech peak are tracked over the stretches seen so far (the
    lowest floor and highest peak of the last two stretches), so a quiet stretch after loud
    ones still counts as quiet, and a noisy recording's floor rises with its noise.
    """

    def __init__(self):
        self._floors, self._peaks = [], []

    def pauses(self, x16: np.ndarray, offset: float, energy_db=None) -> list:
        """Quiet runs of one stretch: [(start_s, end_s)] (file seconds). ``energy_db``: the
        stretch's ``frame_energy_db`` when the caller has it already."""
        e = frame_energy_db(x16) if energy_db is None else energy_db
        if len(e) == 0:
            return []
        self._floors = (self._floors + [np.percentile(e, FLOOR_PERCENTILE)])[-2:]
        self._peaks = (self._peaks + [np.percentile(e, PEAK_PERCENTILE)])[-2:]
        floor, peak = min(self._floors), max(self._peaks)
        thr = max(floor + GATE_FLOOR_DB, peak - GATE_RELATIVE_DB, GATE_ABSOLUTE_DB)
        min_len = int(round(GATE_MIN_PAUSE_S * _phones.FRAME_RATE))
        return [(offset + k / _phones.FRAME_RATE, offset + j / _phones.FRAME_RATE)
                for k, j in long_runs(e < thr, min_len)]


def long_runs(mask, min_len: int) -> list:
    """The runs of True in ``mask`` at least ``min_len`` long: [(start, stop)], stop exclusive."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, np.int8), [0]]))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    keep = stops - starts >= min_len
    return list(zip(starts[keep].tolist(), stops[keep].tolist()))


def apply_pauses(segments, pauses) -> list:
    """Segments with the stretches of ``pauses`` [(start_s, end_s)] made ``sil``."""
    if not pauses:
        return list(segments)
    out = []
    for a, b, p in segments:
        pieces = [(a, b)]
        for q0, q1 in pauses:
            nxt = []
            for s0, s1 in pieces:
                if q1 <= s0 or q0 >= s1:
                    nxt.append((s0, s1))
                    continue
                if s0 < q0:
                    nxt.append((s0, q0))
                if q1 < s1:
                    nxt.append((q1, s1))
            pieces = nxt
        if p == "sil":
            out.append((a, b, p))
            continue
        t = a
        for s0, s1 in pieces:
            if s0 > t:
                out.append((t, s0, "sil"))
            out.append((s0, s1, p))
            t = s1
        if t < b:
            out.append((t, b, "sil"))
    return _phones.merge([s for s in out if s[1] > s[0]])


def quietest_cut(x16: np.ndarray, lo: int, hi: int) -> int:
    """Sample index in [lo, hi) at the centre of the quietest ``CUT_WINDOW_S`` window."""
    e = frame_energy_db(x16[lo:hi])
    if len(e) == 0:
        return hi
    w = max(1, int(CUT_WINDOW_S * _phones.FRAME_RATE))
    p = 10 ** (e / 10)
    if len(p) > w:
        s = np.convolve(p, np.ones(w) / w, mode="valid")
        k = int(np.argmin(s)) + w // 2
    else:
        k = int(np.argmin(p))
    return lo + k * _FRAME + _FRAME // 2


# ---------------------------------------------------------------------- transcripts
#: Common English words: a transcript of 6 words or more with none of them and with accented
#: letters is taken to be in another language (an English list of names has no accents).
_ENGLISH = frozenset("""the a an and or but of to in on at for with from by is are was were be
been am it its this that these those i you he she we they me him her us them my your his our
their not no yes do does did have has had will would can could shall should may might must
what which who how why where when there here so if then than as all some any one just very
oh okay well up out about into over now""".split())


def check_transcript(text, source: str = "transcript") -> list:
    """The words of a transcript, or a one-line ``TranscriptError``.

    Refused: not a string; no words; words in another script (lts.letters); a transcript that
    looks like another language written in Latin letters: of 3 words or more with most of
    them missing from the US English dictionary, or of 6 or more with none of the common
    English words (``_ENGLISH``) and some accented letter.
    """
    from . import lts
    if not isinstance(text, str):
        raise TranscriptError(f"{source}: expected the transcript as text, got {type(text).__name__}")
    for word in text.split():
        try:
            lts.letters(word)
        except FapkitError as exc:
            raise TranscriptError(f"{source}: {exc}") from None
    words = _phones.transcript_words(text)
    if not words:
        raise TranscriptError(f"{source}: the transcript is empty; expected the words spoken "
                              "(plain text)")
    known = _dictionary()
    oov = [w for w in words if w not in known]
    accented = [w for w in text.split() if any(ord(c) > 127 and c.isalpha() for c in w)]
    foreign = (len(words) >= 3 and len(oov) > 0.5 * len(words)) or (
        len(words) >= 6 and not _ENGLISH.intersection(words) and accented)
    if foreign:
        example = ", ".join(repr(w) for w in (oov or accented)[:3])
        raise TranscriptError(
            f"{source}: this does not look like English ({len(oov)} of {len(words)} words not in "
            f"the US English dictionary, e.g. {example}); the aligner's model is US English - "
            "give an English transcript, or none")
    return words


_DICT = None


def _dictionary() -> frozenset:
    """The words of pocketsphinx's bundled CMU dictionary (read once)."""
    global _DICT
    if _DICT is None:
        import os
        path = os.path.join(_phones._model_path(), "cmudict-en-us.dict")
        with open(path, encoding="utf-8", errors="replace") as f:
            _DICT = frozenset(line.split(" ", 1)[0].split("(", 1)[0] for line in f if line.strip())
    return _DICT


def read_transcript(path) -> str:
    """Read a transcript file (Rhubarb's dialog file: plain UTF-8 text; a BOM is allowed).

    Raises
    ------
    TranscriptError
        Not UTF-8 (naming the byte offset), or unreadable.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise TranscriptError(f"{path}: cannot read the transcript ({exc.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TranscriptError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                              f"{exc.start}); expected a plain UTF-8 transcript") from None


class TranscriptAligner:
    """Phones of stretches from a transcript (module doc, step 2).

    Short files (up to ``ALIGN_WHOLE_S``) are aligned in one piece; for longer ones each
    stretch takes the transcript words that word recognition of the stretch matches (difflib
    over the words not yet used), up to the last matched one.
    """

    def __init__(self, words, recogniser, source="<audio>"):
        self.words = list(words)
        self.pos = 0
        self.rec = recogniser
        self.source = source

    def stretch(self, pcm, offset: float, final: bool) -> list:
        n_s = len(pcm) / audio.TARGET_RATE
        if final:
            take = self.words[self.pos:]
        else:
            take = self._match(pcm)
        self.pos += len(take)
        if not take:
            return self.rec.phones(pcm, offset)
        segs = self.rec.align(pcm, take, offset)
        if segs is None:
            heard = self.rec.words(pcm)
            warnings.warn(
                f"{self.source}: the transcript does not fit the audio from {offset:.2f} s to "
                f"{offset + n_s:.2f} s (words {' '.join(take[:8])}{' ...' if len(take) > 8 else ''}); "
                f"recognition heard {heard!r} there and its phones are used",
                AlignmentWarning, stacklevel=5)
            segs = self.rec.phones(pcm, offset)
        return segs

    def _match(self, pcm) -> list:
        import difflib
        heard = self.rec.words(pcm).split()
        rest = self.words[self.pos:]
        if not heard or not rest:
            return []
        window = rest[:max(3 * len(heard) + 10, 20)]
        m = difflib.SequenceMatcher(a=heard, b=window, autojunk=False)
        last = -1
        for blk in m.get_matching_blocks():
            if blk.size:
                last = blk.b + blk.size - 1
        if last < 0:
            # nothing matched: as many words as recognition heard (the best guess)
            return window[:len(heard)]
        return window[:last + 1]


# ---------------------------------------------------------------------- estimator
class PhoneticToFap:
    """The phonetic estimator in a stream: ``feed`` 16 kHz audio, get frames (arrays) back.

    Frames come once the stretch after them is decoded, so latency is up to
    ``MAX_STRETCH_S``: this is the whole-file method; ``SpeechToFap`` (the network) is the
    streaming one.

    Parameters
    ----------
    fps : float
        Output frame rate.
    text : str, optional
        Transcript (plain text): aligned instead of recognised.
    visemes : bool
        Also emit FAP 1.
    recogniser : phones.Recogniser, optional
        Reuse decoders across files (they take ~0.2-1 s to load).
    source : str
        Name used in warnings.
    max_stretch_s : float
        Longest stretch handed to pocketsphinx (s).
    network : SpeechToFap, optional
        The network estimator at 16 kHz (``estimator.blend_network``), fed the same audio: its
        frames enter open_jaw (``autojaw``) and its PP closes the lips (``network_closure``):
        what ``auto`` does without a transcript. With it, the lip-closure detector
        (``bilabial.BilabialDetector``) runs on the same audio and closes the lips too.
    """

    def __init__(self, fps: float = 30.0, *, text=None, visemes: bool = True, recogniser=None,
                 source: str = "<audio>", max_stretch_s: float = MAX_STRETCH_S, total_s=None,
                 network=None):
        self.fps = audio.check_speech_fps(fps)   # one range for both methods (fapkit.rates)
        self.visemes = bool(visemes)
        self.rec = recogniser if recogniser is not None else _phones.Recogniser(METHOD)
        self.rec.reset()            # the same file gives the same frames whatever came before
        self.source = source
        self.max_len = int(max_stretch_s * audio.TARGET_RATE)
        self.min_len = int(min(MIN_STRETCH_S, 0.5 * max_stretch_s) * audio.TARGET_RATE)
        self.gate = EnergyGate()
        self.denoise = NoiseSuppressor()
        self.aligner = None
        self.whole = False
        if text is not None:
            words = check_transcript(text, "transcript")
            self.aligner = TranscriptAligner(words, self.rec, source)
            # a short file is aligned in one piece: keep it whole when its length is known
            self.whole = total_s is not None and total_s <= ALIGN_WHOLE_S
            if self.whole:
                self.max_len = int(ALIGN_WHOLE_S * audio.TARGET_RATE) + 1
        self._buf = np.zeros(0, np.float32)
        self._buf0 = 0                 # sample index of _buf[0]
        self._segs = []                # segments not yet behind every emitted frame
        self._decoded = 0              # samples decoded so far
        self._n_out = 0                # frames emitted
        self._done = False
        self.n_samples = 0
        self.collect = None            # a list: every segment is also kept there
        self.mask = output_mask(self.visemes)
        self.network = network
        self._net_vals = np.zeros((0, len(_network.OUTPUT_FAPS)))   # the network's FAPU,
        self._net_vis = np.zeros(0, np.int64)       # viseme_select1, frames _net0 ...
        self._net_pp = np.zeros(0, np.float64)      # ... and its PP probability
        self._net0 = 0
        self._pp_reach = int(np.ceil(PP_REACH_S * self.fps)) + 1    # frames
        self.detector = bilabial.BilabialDetector() if network is not None else None
        self._det_t = np.zeros(0)                   # the detector's frame times (s) and
        self._det_p = np.zeros((0, 3))              # probabilities, of the frames not yet
                                                    # behind every frame

    def _feed_network(self, x, final: bool) -> None:
        if self.network is None:
            return
        with warnings.catch_warnings():
            # the audio's warnings (clipping ...) come once, from the phonetic side
            warnings.simplefilter("ignore", AudioWarning)
            part = self.network.flush_arrays() if final else self.network.feed_arrays(x)
        if len(part[0]):
            self._net_vals = np.concatenate([self._net_vals, part[1].astype(np.float64)])
            self._net_vis = np.concatenate([self._net_vis, part[2][:, 0].astype(np.int64)])
            probs = self.network.last_probabilities
            pp = probs[:, _PP] if probs is not None else np.zeros(len(part[0]))
            self._net_pp = np.concatenate([self._net_pp, pp])

    def _feed_detector(self, x, final: bool) -> None:
        if self.detector is None:
            return
        t, p = self.detector.flush() if final else self.detector.feed(x)
        self._det_t = np.concatenate([self._det_t, t])
        self._det_p = np.concatenate([self._det_p, p])

    def _detector_pauses(self, a: float, b: float) -> list:
        """Runs of >= DETECTOR_MIN_PAUSE_S of the detector's frames centred in [a, b) s whose
        P(pause) reaches DETECTOR_PAUSE_PROBABILITY: [(start_s, end_s)] (a frame is 10 ms)."""
        if self.detector is None:
            return []
        inside = (self._det_t >= a) & (self._det_t < b)
        t = self._det_t[inside]
        quiet = self._det_p[inside, bilabial.PAUSE] >= DETECTOR_PAUSE_PROBABILITY
        half = 0.5 * bilabial.FRAME_S
        min_len = int(round(DETECTOR_MIN_PAUSE_S / bilabial.FRAME_S))
        return [(max(a, t[k] - half), min(b, t[j - 1] + half))
                for k, j in long_runs(quiet, min_len)]

    def _detector_frames(self, t: np.ndarray):
        """(times, P(/p b m/)) of the detector's frames within ``PP_REACH_S`` of frame times
        ``t`` (for ``fap_frames``); frames no later frame needs are dropped."""
        if self.detector is None or not len(t):
            return None
        keep = (self._det_t >= t[0] - PP_REACH_S - bilabial.FRAME_S) & \
               (self._det_t <= t[-1] + PP_REACH_S + bilabial.FRAME_S)
        out = (self._det_t[keep], self._det_p[keep, bilabial.BILABIAL])
        later = self._det_t >= t[-1] - PP_REACH_S - bilabial.FRAME_S
        self._det_t, self._det_p = self._det_t[later], self._det_p[later]
        return out

    def _network_frames(self, k0: int, k1: int):
        """((FAPU, viseme_select1) of frames k0..k1-1, (times, PP probabilities, block length)
        of the frames within ``PP_REACH_S`` that the network has given) for ``fap_frames``; the
        network's last frame is repeated if it has fewer (the two count blocks alike, so at most
        at the very end). Frames no later frame needs are dropped."""
        if self.network is None:
            return None, None
        vals = self._net_vals[k0 - self._net0:k1 - self._net0]
        vis1 = self._net_vis[k0 - self._net0:k1 - self._net0]
        if len(vals) < k1 - k0:
            if len(self._net_vals):
                last_v, last_s = self._net_vals[-1], self._net_vis[-1]
            else:
                last_v, last_s = np.zeros(len(_network.OUTPUT_FAPS)), vis.viseme_number("sil")
            pad = k1 - k0 - len(vals)
            vals = np.concatenate([vals, np.tile(last_v, (pad, 1))])
            vis1 = np.concatenate([vis1, np.full(pad, last_s, np.int64)])
        j0 = max(self._net0, k0 - self._pp_reach)
        j1 = min(self._net0 + len(self._net_pp), k1 + self._pp_reach)
        pp = self._net_pp[j0 - self._net0:j1 - self._net0]
        b = features.block_boundaries(j0, j0 + len(pp), self.fps, audio.TARGET_RATE)
        pp_frames = (0.5 * (b[:-1] + b[1:]) / audio.TARGET_RATE, pp, 1.0 / self.fps)
        drop = max(0, min(k1 - self._pp_reach - self._net0, len(self._net_pp)))
        self._net_vals, self._net_vis = self._net_vals[drop:], self._net_vis[drop:]
        self._net_pp = self._net_pp[drop:]
        self._net0 += drop
        return (vals, vis1), pp_frames

    # ------------------------------------------------------------------ stretches
    def _decode(self, pcm: np.ndarray, offset: float, final: bool) -> None:
        energy = frame_energy_db(pcm)            # for the noise check and the pause gate
        heard = self.denoise(pcm, energy)         # what pocketsphinx decodes (denoise.py)
        if self.aligner is not None:
            segs = self.aligner.stretch(heard, offset, final)
        else:
            segs = self.rec.phones(heard, offset)
        segs = apply_pauses(segs, self.gate.pauses(pcm, offset, energy))
        end = offset + len(pcm) / audio.TARGET_RATE
        segs = apply_pauses(segs, self._detector_pauses(offset, end))
        self._segs.extend(segs)
        if self.collect is not None:
            self.collect.extend(segs)
        self._decoded += len(pcm)

    def _cut_ready(self, final: bool) -> None:
        while len(self._buf) >= self.max_len or (final and len(self._buf)):
            if final and len(self._buf) < self.max_len:
                cut = len(self._buf)
            else:
                cut = quietest_cut(self._buf, self.min_len, self.max_len)
                if self.detector is not None and not final:
                    # the stretch's pauses need the detector's frames up to its end; they come
                    # with the next feed (the cut does not move: it only looks at max_len)
                    end_s = (self._buf0 + cut) / audio.TARGET_RATE
                    if not len(self._det_t) or self._det_t[-1] < end_s - bilabial.FRAME_S:
                        break
            pcm, self._buf = self._buf[:cut], self._buf[cut:]
            offset = self._buf0 / audio.TARGET_RATE
            self._buf0 += cut
            self._decode(pcm, offset, final and not len(self._buf))

    # ------------------------------------------------------------------ frames
    def _emit(self, final: bool) -> tuple:
        n_total = features_n_blocks(self.n_samples, self.fps) if final else None
        b = None
        # frames whose neighbourhood (REACH_S) is decoded
        horizon = self._decoded / audio.TARGET_RATE - (0.0 if final else HORIZON_S)
        k0 = self._n_out
        if final:
            k1 = n_total
        else:
            k1 = k0
            per = audio.TARGET_RATE / self.fps
            k1 = max(k0, int((horizon * audio.TARGET_RATE) / per) - 1)
        if k1 <= k0:
            return _empty()
        b = features.block_boundaries(k0, k1, self.fps, audio.TARGET_RATE)
        t = 0.5 * (b[:-1] + b[1:]) / audio.TARGET_RATE
        if not final:
            keep = t < horizon
            if self.network is not None:
                # a frame's lips need the network's PP of the frames around it
                keep &= np.arange(k0, k1) < self._net0 + len(self._net_pp) - self._pp_reach
            if self.detector is not None:
                # ... and the detector's frames up to PP_REACH_S after it
                last = self._det_t[-1] if len(self._det_t) else -1.0
                keep &= t + PP_REACH_S + bilabial.FRAME_S <= last
            t = t[keep]
            k1 = k0 + len(t)
            if k1 <= k0:
                return _empty()
        net, pp = self._network_frames(k0, k1)
        values, fap1 = fap_frames(self._segs, t, self.visemes, net, pp, self._detector_frames(t))
        self._n_out = k1
        # drop the segments out of reach of every later frame
        t_next = t[-1] if len(t) else 0.0
        self._segs = [s for s in self._segs if s[1] > t_next - REACH_S - 0.05]
        return np.arange(k0, k1, dtype=np.int64), values, fap1

    # ------------------------------------------------------------------ API
    def feed_arrays(self, x16) -> tuple:
        """Push mono 16 kHz samples (float, full scale +-1); returns the frames now final:
        frame numbers int64 (k,), values int32 (k, 68) FAPU (``mask`` says which FAPs are
        sent), FAP 1 fields int32 (k, 4)."""
        if self._done:
            raise FapkitError("PhoneticToFap: feed after flush; make a new estimator")
        x = np.asarray(x16, np.float32).reshape(-1)
        self.n_samples += len(x)
        self._buf = np.concatenate([self._buf, x]) if len(self._buf) else x.copy()
        self._feed_network(x, final=False)
        self._feed_detector(x, final=False)
        self._cut_ready(final=False)
        return self._emit(final=False)

    def flush_arrays(self) -> tuple:
        """End of input: the remaining frames (see ``feed_arrays``)."""
        if self._done:
            raise FapkitError("PhoneticToFap: flush called twice")
        self._done = True
        self._feed_network(None, final=True)
        self._feed_detector(None, final=True)
        self._cut_ready(final=True)
        return self._emit(final=True)


def output_mask(visemes: bool = True) -> np.ndarray:
    """The FAPs the estimator sends, bool (68,): ``OUTPUT_FAPS`` (and FAP 1)."""
    m = np.zeros(spec.NUM_FAPS, bool)
    m[[spec.fap(n).index for n in OUTPUT_FAPS]] = True
    if visemes:
        m[spec.fap(1).index] = True
    return m


def fap_frames(segments, times, visemes: bool = True, network=None, network_pp=None,
               detector_pp=None) -> tuple:
    """FAPs from phone segments at frame times (module doc, step 4).

    Parameters
    ----------
    segments : list of (start_s, end_s, phone)
        Phones (ARPAbet as visemes.PHONE_VISEMES knows them; ``sil``/``pau`` for pauses)
        covering at least the neighbourhood (0.3 s) of ``times``.
    times : ndarray, float (n,), seconds
    visemes : bool
        Compute FAP 1 (else zeros).
    network : (ndarray, ndarray), optional
        The network's frames at the same times: FAPU (n, 5) of FAPs 3, 6, 7, 12, 13 and FAP 1
        viseme_select1 (n,). open_jaw is then ``auto``'s combination of both (``autojaw``),
        and the lips are placed against that jaw.
    network_pp : (ndarray, ndarray, float), optional
        Block centre times (s), the network's PP probability there and the block length (s),
        covering ``times`` +- ``PP_REACH_S``: the lips also close where it is high
        (``network_closure``).
    detector_pp : (ndarray, ndarray), optional
        The lip-closure detector's frame centre times (s) and P(/p b m/) (``bilabial``), over
        the same span: the lips also close where it reaches ``DETECTOR_PROBABILITY``.

    Returns
    -------
    values : ndarray, int32 (n, 68)
        FAPU; the columns of ``OUTPUT_FAPS`` set, limited to each FAP's typical range.
    fap1 : ndarray, int32 (n, 4)
        viseme_select1, viseme_select2, viseme_blend, viseme_def.
    """
    t = np.asarray(times, np.float64)
    segs = vis.phones_to_visemes(segments) if segments else []
    mouth_n, _ = vis.viseme_trajectories(segs, t, reach=REACH_S)
    mouth = mouth_n * _MOUTH_SCALE
    fap1 = (vis.fap1_from_segments(segs, t, reach=REACH_S) if visemes or network is not None
            else np.zeros((len(t), 4), np.int32))
    if network is not None:
        # the phonetic frame as it would be sent, then auto's jaw from both methods' frames
        lips = vis.lip_trajectories(segs, t, mouth[:, 0], reach=REACH_S)
        sent = np.rint(np.clip(np.concatenate([mouth, lips], axis=1), _LO, _HI))
        X = autojaw.features(sent, fap1[:, 0], network[0], network[1])
        mouth[:, 0] = autojaw.combine(mouth[:, 0], X, autojaw.weights())
    closure = None if network_pp is None else network_closure(t, *network_pp)
    if detector_pp is not None:
        d = network_closure(t, *detector_pp, bilabial.FRAME_S, DETECTOR_PROBABILITY)
        closure = d if closure is None else np.maximum(closure, d)
    lips = vis.lip_trajectories(segs, t, mouth[:, 0], reach=REACH_S, closure=closure)
    vals = np.clip(np.concatenate([mouth, lips], axis=1), _LO, _HI)
    values = np.zeros((len(t), spec.NUM_FAPS), np.int32)
    values[:, _COLS] = np.rint(vals).astype(np.int32)
    if not visemes:
        fap1 = np.zeros((len(t), 4), np.int32)
    return values, fap1


def network_closure(times, pp_times, pp, block_s: float, threshold=None) -> np.ndarray:
    """The lip closure gate of ``auto`` from PP probabilities, float (n,) in [0, 1]: 1 over each
    block (``block_s`` long, centred at ``pp_times``) whose probability reaches ``threshold``
    (default ``NETWORK_PP_PROBABILITY``, for the network's blocks; ``DETECTOR_PROBABILITY`` for
    the detector's 10 ms frames), with the tails of a /p b m/ segment's gate
    (``visemes.CLOSURE_TAU``) around it, cut to 0 beyond ``PP_REACH_S`` (so a frame's gate
    depends on the blocks within that of it only, however the audio was chunked)."""
    t = np.asarray(times, np.float64)
    out = np.zeros(len(t))
    pp_times = np.asarray(pp_times, np.float64)
    if threshold is None:
        threshold = NETWORK_PP_PROBABILITY
    on = pp_times[np.asarray(pp, np.float64) >= threshold]
    if len(on) == 0 or len(t) == 0:
        return out
    gap = np.abs(t[:, None] - on[None, :])
    gate = np.exp(-np.maximum(0.0, gap - 0.5 * block_s) / vis.CLOSURE_TAU)
    gate[gap > PP_REACH_S] = 0.0
    return gate.max(axis=1)


def segments_to_fap(segments, n_samples16: int, fps: float = 30.0, visemes: bool = True,
                    name: str = "phonetic") -> FapSequence:
    """A FapSequence from phone segments for audio of ``n_samples16`` samples at 16 kHz: one
    frame per complete block of 1/fps s, at the block centres (``fap_frames``)."""
    n = features_n_blocks(int(n_samples16), fps)
    b = features.block_boundaries(0, n, fps, audio.TARGET_RATE)
    values, fap1 = fap_frames(segments, 0.5 * (b[:-1] + b[1:]) / audio.TARGET_RATE, visemes)
    return FapSequence(fps, np.arange(n), np.tile(output_mask(visemes), (n, 1)), values, fap1,
                       None, name)


_MOUTH_SCALE = normalization_scale()[[spec.fap(n).index for n in MOUTH_FAPS]]
_COLS = np.array([spec.fap(n).index for n in OUTPUT_FAPS])
_PP = vis.viseme_number("PP")                          # column of SpeechToFap.last_probabilities
#: Reach (s) of a PP block's lip closure gate (``network_closure``; its tail is 0.4 % there).
PP_REACH_S = 0.1
_LO = np.array([spec.fap(n).typical_min for n in OUTPUT_FAPS], np.float64)
_HI = np.array([spec.fap(n).typical_max for n in OUTPUT_FAPS], np.float64)


def features_n_blocks(n_samples16: int, fps: float) -> int:
    """Complete blocks of 1/fps s in ``n_samples16`` samples (as corpus.n_blocks)."""
    from .corpus import n_blocks
    return n_blocks(n_samples16, fps)


def _empty() -> tuple:
    return (np.zeros(0, np.int64), np.zeros((0, spec.NUM_FAPS), np.int32),
            np.zeros((0, 4), np.int32))


#: Seconds of audio pushed through the estimator at a time by ``phonetic_to_fap``.
FEED_S = 10.0


def phone_segments(samples, rate, *, text=None, recogniser=None) -> list:
    """Phone segments of a recording, after the pause gate; recognised, or aligned to ``text``.

    Parameters
    ----------
    samples : array_like, float (n,) or (n, channels); rate : int (Hz)
    text : str, optional
    recogniser : phones.Recogniser, optional

    Returns
    -------
    list of (start_s, end_s, phone)
        Seconds from the start; phones as phones.py names them (``sil`` in pauses).
    """
    x16 = _prepare(samples, rate, "phone_segments")
    est = PhoneticToFap(text=text, recogniser=recogniser, total_s=len(x16) / audio.TARGET_RATE)
    est.collect = []
    step = int(FEED_S * audio.TARGET_RATE)
    for i in range(0, len(x16), step):
        est.feed_arrays(x16[i:i + step])
    est.flush_arrays()
    return _phones.merge(est.collect)


def _prepare(samples, rate, what) -> np.ndarray:
    """float32 mono (n,) at 16 kHz from samples (n,) / (n, ch) at ``rate``."""
    if rate is None:
        raise ArgumentError(f"{what}: pass rate= (Hz) with the samples")
    x = audio.mix_to_mono(np.asarray(samples), source="<array>")
    x = audio.check_samples(x, source="<array>")
    rate = audio.check_speech_rate(rate, source="<array>")
    if rate != audio.TARGET_RATE:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AudioWarning)
            x = audio.resample(x, rate, audio.TARGET_RATE, source="<array>")
    return x


def phonetic_to_fap(samples, rate, *, fps: float = 30.0, text=None, progress: bool = False,
                    visemes: bool = True, recogniser=None, network=None) -> FapSequence:
    """Estimate FAPs from speech by phone recognition (or transcript alignment) and visemes.

    Parameters
    ----------
    samples : array_like, float (n,) or (n, channels)
        Speech, full scale +-1 (channels are averaged).
    rate : int
        Sample rate in Hz (resampled to 16 kHz).
    fps : float
        Output frame rate.
    text : str, optional
        What was said (plain text, US English): force-aligned instead of recognised.
    progress : bool
        Show a progress bar (tqdm, stderr).
    visemes : bool
        Also write FAP 1 (viseme_select1/2, blend).
    recogniser : phones.Recogniser, optional
        Decoders to reuse across calls.
    network : SpeechToFap, optional
        A fresh network estimator at 16 kHz (``estimator.blend_network``) whose frames enter
        open_jaw (``autojaw``) and whose PP closes the lips (``network_closure``).

    Returns
    -------
    FapSequence
        One frame per complete block of 1/fps s: FAPs 3, 6, 7, 12, 13 and the lip FAPs
        ``visemes.LIP_FAPS`` (4, 5, 8-11, 16, 17, 51, 52, 55-58) in FAPU (MNS, MW), neutral (0)
        in pauses, and FAP 1.

    Raises
    ------
    FapkitError
        Bad samples or rate; audio shorter than one block.
    TranscriptError
        An empty transcript, or one not in English.

    Warns
    -----
    AlignmentWarning
        The transcript did not fit a stretch (named by its time span); recognition was used.
    """
    x16 = _prepare(samples, rate, "phonetic_to_fap")
    total = len(x16) / audio.TARGET_RATE
    est = PhoneticToFap(fps, text=text, visemes=visemes, recogniser=recogniser,
                        source="<array>", total_s=total, network=network)
    parts = []
    step = int(FEED_S * audio.TARGET_RATE)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=round(total, 1), unit="s", desc="phonetic", file=sys.stderr)
    try:
        for i in range(0, len(x16), step):
            parts.append(est.feed_arrays(x16[i:i + step]))
            if bar is not None:
                bar.update(round(min(step, len(x16) - i) / audio.TARGET_RATE, 1))
        parts.append(est.flush_arrays())
    finally:
        if bar is not None:
            bar.close()
    numbers = np.concatenate([p[0] for p in parts])
    if len(numbers) == 0:
        raise FapkitError(f"<array>: audio shorter than one block of 1/{fps:g} s; nothing to "
                          "estimate")
    values = np.concatenate([p[1] for p in parts])
    fap1 = np.concatenate([p[2] for p in parts])
    mask = np.tile(est.mask, (len(numbers), 1))
    return FapSequence(fps, numbers, mask, values, fap1, None, "phonetic")
