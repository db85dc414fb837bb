"""The streaming speech-to-FAP estimator (paper sections 4 and 5) and its one-shot wrapper.

Pipeline per block of 1/fps s: resample to 16 kHz (fapkit.audio.StreamResampler) -> energy and
LPC (features) -> standardise, stack context -> network -> pause decay (pauses from vad.py, or
the paper's energy rule for the paper's network) -> eq. 9 low-pass ->
FAPU (postprocess) -> FAP 1 viseme (visemes) -> the streaming lip-closure and pause detector's
pauses and PP (bilabial.py; networks with look-ahead). Every stage keeps its own state, so audio can
be fed in chunks of any size and the frames are the same as for one call on the whole signal.

Latency: frame ``i`` is emitted once the block ``i + future + 1`` is complete: ``future``
blocks of look-ahead for the network (0 for the paper's network, 1 for the shipped context
model) plus one for the eq. 9 filter, so at most two frames (plus the resampler's filter
delay, about 10 periods of the slower rate, when the input is not at 16 kHz).
"""
from __future__ import annotations

import numpy as np

from .. import audio as audio_io, spec
from ..errors import ArgumentError, FapkitError
from ..stream import NUM_VISEME_FIELDS, FapSequence
from . import audio, bilabial, postprocess, visemes as vis
from .features import FeatureExtractor, block_boundaries
from .network import OUTPUT_FAPS, load_network
from .vad import SpeechDetector


_EMPTY = (np.zeros(0, np.int64), np.zeros((0, len(OUTPUT_FAPS)), np.int32),
          np.zeros((0, NUM_VISEME_FIELDS), np.int32))

#: FAP 1 says PP (the lips pressed together on the head) wherever the viseme head gives PP at
#: least this probability (weights with a viseme head; visemes.fap1_from_probabilities). The
#: head hears /p b m/ at low probabilities: with the shipped default on Drascula train / val,
#: /p b m/ closed (the tools/eval_speech.py measure) 63.9 / 65.2 % with the most probable
#: viseme only, **0.15: 70.6 / 72.8 %**, 0.1: 83.4 / 85.9 %; lips closed at other phones 19.6 /
#: 19.5 % -> 21.5 / 21.3 % -> 28.9 / 31.1 %; open_jaw unchanged (0.2 and above: no change).
#: Rule: the lowest value whose step from the one before gains at least 1.5 points of /p b m/
#: per point of closures elsewhere on both (0.15 -> 0.1: 1.7 and 1.3).
PP_MIN_PROBABILITY = 0.15

#: The streaming lip-closure and pause detector (bilabial.py with ``weights/bilabial_stream.npz``:
#: 20 ms frames, 16 channels, 40 ms of look-ahead, so it fits in the two frames of latency the
#: network has anyway; about 0.15 s of CPU per 10 minutes). Networks with look-ahead use it
#: (``detector="auto"``): a frame is neutral (FAPs 0, FAP 1 sil) where the block's mean P(pause)
#: reaches DETECTOR_PAUSE_PROBABILITY, and FAP 1 says PP where the block's highest P(/p b m/)
#: reaches DETECTOR_PP_PROBABILITY (open_jaw untouched). Chosen on Drascula val and its six
#: condition copies (mean of the seven; open_jaw r / pause frames near neutral / speech frames
#: open / /p b m/ closed / lips closed at other phones): off 0.738 / 91.6 / 86.9 / 64.6 / 25.8 %.
#: PP alone: 0.6: 64.6 / 25.9 %, 0.5: 68.0 / 26.4 %, **0.4: 74.5 / 28.8 %**, 0.3: 81.5 / 33.7 %
#: (the rule of PP_MIN_PROBABILITY; 0.4 -> 0.3 gains 1.4 points per point). Pauses alone: 0.5:
#: 93.6 / 86.3 %, **0.4: 94.3 / 85.9 %**, 0.3: 94.9 / 85.2 % (the rule of
#: phonetic.DETECTOR_PAUSE_PROBABILITY: the most pause frames with speech frames open down by at
#: most 1 point). Both: 0.739 / 94.3 / 85.9 / 74.5 / 29.2 %. A 24-channel detector heard more
#: (77.8 % /p b m/) but took the network under 1000x real time in float64 (975x; float32
#: products, 1112x, round differently for different chunk sizes).
STREAM_DETECTOR = bilabial.WEIGHTS.with_name("bilabial_stream.npz")
DETECTOR_PP_PROBABILITY = 0.4
DETECTOR_PAUSE_PROBABILITY = 0.4


class SpeechToFap:
    """Streaming estimator: ``feed`` audio chunks, get ``FapFrame`` objects back.

    Parameters
    ----------
    weights : None, "paper", str/Path or Network
        None: the shipped default ("context": the paper's network with 2 past and 1 future
        block of context, reflection coefficients, hidden layers 128-64, viseme head);
        "paper": the paper's 11-input 20-15-5 network; or a ``.npz`` from ``fapkit train``.
    fps : float
        Output frame rate (blocks per second); the network was trained at 30.
    visemes : bool
        Also emit FAP 1 (viseme_select1/2, blend) from the estimated mouth.
    rate : int
        Sample rate of the chunks passed to ``feed`` (resampled to 16 kHz).
    pause_floor_db, pause_relative_db : float
        Energy pause rule (postprocess.py).
    pause_tau : float or None
        Decay time constant in pauses, s (postprocess.py); None: the weights' ``meta["pause_tau"]``
        when they have one, else ``postprocess.PAUSE_TAU``.
    pauses : "auto", "vad" or "energy"
        How pauses are found. "vad": the noise-floor tracker of vad.py (speech vs room
        noise, hum, breaths, codec artefacts; it decides block ``i`` with block ``i + 1``, so
        it adds no latency to a network with one block of look-ahead); "energy": the energy
        rule of the paper (postprocess.detect_pauses: below ``pause_floor_db`` or
        ``pause_relative_db`` under the running peak). "auto" (default): "vad" for a network
        with look-ahead (the shipped default), "energy" for one without (the paper's
        network, kept as the paper and its model card describe it, at one frame of latency).
    detector : "auto" or bool
        Run the streaming lip-closure and pause detector (``DETECTOR_PP_PROBABILITY``). "auto"
        (default): for networks with look-ahead (the shipped default), not for the paper's.

    Examples
    --------
    >>> est = SpeechToFap(rate=44100)                      # doctest: +SKIP
    >>> for chunk in chunks: frames += est.feed(chunk)     # doctest: +SKIP
    >>> frames += est.flush()                              # doctest: +SKIP
    """

    def __init__(self, weights=None, fps=30.0, visemes: bool = True, rate: int = audio.TARGET_RATE,
                 pause_floor_db: float = postprocess.PAUSE_FLOOR_DB,
                 pause_relative_db: float = postprocess.PAUSE_RELATIVE_DB,
                 pause_tau: float | None = None, pauses: str = "auto", detector="auto"):
        self.net = load_network(weights)
        if pauses not in ("auto", "vad", "energy"):
            raise ArgumentError(f"SpeechToFap: pauses must be 'auto', 'vad' or 'energy', got {pauses!r}")
        if pauses == "auto":
            pauses = "vad" if self.net.future >= 1 else "energy"
        self.pauses = pauses
        self.fps = audio.check_speech_fps(fps)
        self.visemes = bool(visemes)
        self.rate = audio.check_speech_rate(rate, source="SpeechToFap")
        self.resampler = audio_io.StreamResampler(self.rate, audio.TARGET_RATE)
        self.fx = FeatureExtractor(self.fps, audio.TARGET_RATE)
        self.pause_floor_db, self.pause_relative_db = pause_floor_db, pause_relative_db
        if pause_tau is None:         # the weights' own choice (their model card), else the default
            pause_tau = float(self.net.meta.get("pause_tau") or postprocess.PAUSE_TAU)
        self.pause_tau = pause_tau
        self.decay = postprocess.PauseDecay(postprocess.decay_factor(self.fps, pause_tau))
        # look-ahead 1 when the network waits for the next block anyway (no added latency)
        self._vad = (SpeechDetector(self.fps, lookahead=min(1, self.net.future))
                     if pauses == "vad" else None)
        k = self.net.n_inputs // (1 + self.net.past + self.net.future)
        self._feat = np.zeros((0, k))          # standardised features of blocks _feat0 ..
        self._feat_pause = np.zeros(0, bool)
        self._feat0 = 0
        self._n_net = 0                     # frames through the network so far
        self._use_head = self.visemes and self.net.has_viseme_head
        # /p b m/ jaw closure from the viseme head, when the weights ask for it (their card)
        self._closure = (float(self.net.meta.get("bilabial_closure") or 0.0)
                         if self.net.has_viseme_head else 0.0)
        width = len(OUTPUT_FAPS) + (spec.NUM_VISEMES if self._use_head else 0)
        self._out = np.zeros((0, width))      # decayed outputs (+ viseme probs) of frames _out0 ..
        self._out_pause = np.zeros(0, bool)
        self._out0 = 0
        self._n_out = 0                     # frames emitted
        self._first = None                  # p of frame 0 (start padding of eq. 9)
        self._done = False
        self._source = "SpeechToFap"
        #: The viseme head's probabilities (filtered by eq. 9 as the FAPs are), float (k, 15),
        #: of the frames the last ``feed_arrays`` / ``flush_arrays`` returned; None without a
        #: viseme head or with ``visemes=False``.
        self.last_probabilities = None
        self._clips = audio.ClipCounter(self._source)
        if detector == "auto":
            detector = self.net.future >= 1
        # the detector's statistics of blocks _dk0 ..., columns: highest P(/p b m/), summed
        # P(pause), frame count; _ddone blocks have all their frames
        self._det = bilabial.BilabialDetector(STREAM_DETECTOR) if detector else None
        self._dk0, self._ddone = 0, 0
        self._dstat = np.zeros((0, 3))

    @property
    def latency_frames(self) -> int:
        """Algorithmic latency in frames at 16 kHz input (network look-ahead + eq. 9)."""
        return self.net.future + 1

    @property
    def frames_out(self) -> int:
        return self._n_out

    # ------------------------------------------------------------------ core
    def _feed_detector(self, samples16: np.ndarray, final: bool) -> None:
        """The detector's new frames into per-block statistics (blocks as the features')."""
        t, p = self._det.flush() if final else self._det.feed(samples16)
        if final:
            self._ddone = np.iinfo(np.int64).max
        if not len(t):
            return
        centre = np.rint(t * audio.TARGET_RATE).astype(np.int64)      # j * hop + WIN / 2
        # block boundaries far enough to hold the next frame's centre too
        n = int((centre[-1] + self._det.hop) * self.fps / audio.TARGET_RATE) + 2 - self._dk0
        b = block_boundaries(self._dk0, self._dk0 + n, self.fps, audio.TARGET_RATE)
        k = np.searchsorted(b, centre, side="right") - 1
        self._grow_detector_blocks(n)
        np.maximum.at(self._dstat[:, 0], k, p[:, bilabial.BILABIAL])
        np.add.at(self._dstat[:, 1], k, p[:, bilabial.PAUSE])
        np.add.at(self._dstat[:, 2], k, 1.0)
        if not final:
            # a block is complete once the next frame would be centred past its end
            self._ddone = self._dk0 + int(np.searchsorted(b[1:], centre[-1] + self._det.hop,
                                                          side="right"))

    def _grow_detector_blocks(self, n: int) -> None:
        """Rows for at least ``n`` blocks from _dk0 (zeros: no detector frame yet)."""
        if len(self._dstat) < n:
            self._dstat = np.concatenate([self._dstat, np.zeros((n - len(self._dstat), 3))])

    def _detector_blocks(self, i0: int, i1: int) -> tuple:
        """(pause, PP) bool (i1 - i0,) of output frames i0 .. i1 - 1; older blocks dropped."""
        self._grow_detector_blocks(i1 - self._dk0)   # the last blocks may have no frame
        most, total, count = self._dstat[i0 - self._dk0:i1 - self._dk0].T
        pause = (total >= DETECTOR_PAUSE_PROBABILITY * np.maximum(count, 1.0)) & (count > 0)
        pp = most >= DETECTOR_PP_PROBABILITY
        self._dstat = self._dstat[i1 - self._dk0:]
        self._dk0 = i1
        return pause, pp

    def _run(self, samples16: np.ndarray, final: bool) -> tuple:
        """Advance the pipeline; returns (frame numbers (k,), FAPU (k, 5) int32, viseme (k, 4))."""
        net, past, future = self.net, self.net.past, self.net.future
        self.last_probabilities = np.zeros((0, spec.NUM_VISEMES)) if self._use_head else None
        f = self.fx.feed(samples16)
        if self._det is not None:
            self._feed_detector(samples16, final)
        if self._vad is not None:
            # the detector sees every sample (it keeps its own blocks, the same boundaries)
            speech = self._vad.feed(samples16)
            if final:
                speech = np.concatenate([speech, self._vad.flush()])
            if len(speech):
                self._feat_pause = np.concatenate([self._feat_pause, ~speech])
        if not final and len(f["inputs"]) == 0:
            return _EMPTY
        if len(f["inputs"]):
            if self._vad is None:
                pause = postprocess.detect_pauses(f["energy_db"], f["peak_db"],
                                                  self.pause_floor_db, self.pause_relative_db)
                self._feat_pause = np.concatenate([self._feat_pause, pause])
            self._feat = np.concatenate([self._feat, net.standardise(f[net.feature_key])])
        n_blocks = self.fx.blocks_done
        upto = n_blocks if final else n_blocks - future
        upto = min(upto, self._feat0 + len(self._feat_pause))     # blocks with a pause decision
        if upto > self._n_net:
            idx = np.arange(self._n_net, upto)
            X = np.concatenate([self._feat[np.clip(idx + off, 0, n_blocks - 1) - self._feat0]
                                for off in range(-past, future + 1)], axis=1)
            y = net.forward(X)
            pz = self._feat_pause[idx - self._feat0]
            probs = net.viseme_probabilities(X) if (self._use_head or self._closure) else None
            if self._closure:
                y = postprocess.bilabial_closure(y, probs[:, vis.viseme_number("PP")],
                                                 self._closure)
            p = self.decay.apply(y, pz)
            if self._use_head:
                # viseme probabilities ride along with the FAPs (filtered by eq. 9 too)
                p = np.concatenate([p, probs], axis=1)
            if self._first is None:
                self._first = p[0].copy()
            self._out = np.concatenate([self._out, p])
            self._out_pause = np.concatenate([self._out_pause, pz])
            self._n_net = upto
            keep = max(0, upto - past) - self._feat0
            if keep > 0:
                self._feat, self._feat_pause = self._feat[keep:], self._feat_pause[keep:]
                self._feat0 += keep
        out_upto = self._n_net if final else self._n_net - 1
        if self._det is not None and not final:
            out_upto = min(out_upto, self._ddone)       # frames wait for their detector blocks
        if out_upto <= self._n_out:
            return (np.zeros(0, np.int64), np.zeros((0, len(OUTPUT_FAPS)), np.int32),
                    np.zeros((0, NUM_VISEME_FIELDS), np.int32))
        i0 = self._n_out
        rows = self._out[i0 - self._out0:out_upto - self._out0]
        before = self._out[i0 - 1 - self._out0] if i0 > 0 else self._first
        after = (self._out[out_upto - self._out0] if out_upto < self._n_net else self._out[-1])
        smooth = postprocess.lowpass(rows, before, after)
        k = len(OUTPUT_FAPS)
        if self._use_head:
            self.last_probabilities = smooth[:, k:]
        normalised = postprocess.halved_to_normalised(smooth[:, :k])
        values = postprocess.normalised_to_fapu(normalised)
        pause = self._out_pause[i0 - self._out0:out_upto - self._out0]
        press = None
        if self._det is not None:
            det_pause, press = self._detector_blocks(i0, out_upto)
            values[det_pause] = 0
            pause = pause | det_pause
        if not self.visemes:
            vis_fields = np.zeros((len(values), NUM_VISEME_FIELDS), np.int32)
        elif self._use_head:
            vis_fields = vis.fap1_from_probabilities(smooth[:, k:], pause, PP_MIN_PROBABILITY)
            if press is not None:
                press &= ~pause
                vis_fields[press, 0] = vis.viseme_number("PP")
                vis_fields[press, 2] = spec.high_level_field("viseme_blend").max
        else:
            vis_fields = vis.fap1_from_mouth(normalised, pause)
        self._n_out = out_upto
        keep = (out_upto - 1) - self._out0         # keep the last emitted row for eq. 9
        if keep > 0:
            self._out, self._out_pause = self._out[keep:], self._out_pause[keep:]
            self._out0 += keep
        return np.arange(i0, out_upto, dtype=np.int64), values, vis_fields

    def _frames(self, numbers, values, vis_fields) -> list:
        return list(sequence_from_arrays(numbers, values, vis_fields, self.fps, self.visemes))

    def _check_chunk(self, chunk) -> np.ndarray:
        if self._done:
            raise FapkitError("SpeechToFap: feed() after flush(); make a new estimator")
        x = np.asarray(chunk)
        if x.ndim == 2:
            x = audio_io.mix_to_mono(x, source="SpeechToFap.feed")
        if x.size == 0:
            return np.zeros(0, np.float32)
        x = audio.check_samples(x, source=self._source, clip_warning=False, offset=self._clips.n,
                                rate=self.rate)
        self._clips.add(x)
        if self._clips.n >= self.rate:          # judge clipping over at least a second
            self._clips.report(stacklevel=4)
        return x

    def feed_arrays(self, chunk) -> tuple:
        """Like ``feed`` but returns arrays: frame numbers int64 (k,), FAPU int32 (k, 5) of
        FAPs 3, 6, 7, 12, 13, FAP 1 fields int32 (k, 4)."""
        x = self._check_chunk(chunk)
        return self._run(self.resampler.feed(x), final=False)

    def flush_arrays(self) -> tuple:
        """Like ``flush`` but returns arrays (see ``feed_arrays``)."""
        if self._done:
            raise FapkitError("SpeechToFap: flush() called twice")
        self._done = True
        self._clips.report(stacklevel=4)
        return self._run(self.resampler.flush(), final=True)

    def feed(self, chunk) -> list:
        """Push audio; return the frames now final.

        Parameters
        ----------
        chunk : array_like, float (n,) or (n, channels)
            Samples at the constructor's ``rate``, full scale +-1 (channels are averaged).

        Returns
        -------
        list of FapFrame
            FAPs 3, 6, 7, 12, 13 in FAPU (plus FAP 1 when ``visemes``).
        """
        return self._frames(*self.feed_arrays(chunk))

    def flush(self) -> list:
        """End of input: return the remaining frames (a trailing partial block is dropped)."""
        return self._frames(*self.flush_arrays())


def sequence_from_arrays(numbers, values, vis_fields, fps, visemes=True, name="speech2fap") -> FapSequence:
    """Build a FapSequence from estimator arrays (see ``SpeechToFap.feed_arrays``): frame
    numbers int (k,), FAPU int (k, 5) of ``OUTPUT_FAPS``, FAP 1 fields int (k, 4) (sent only
    when ``visemes``)."""
    values = np.asarray(values)
    return FapSequence.from_tracks({fap: values[:, j] for j, fap in enumerate(OUTPUT_FAPS)}, fps,
                                   frame_numbers=numbers,
                                   viseme=np.asarray(vis_fields) if visemes else None, name=name)


#: The methods of ``speech_to_fap`` and ``fapkit speech2fap --method``.
METHODS = ("auto", "phonetic", "network")


def resolve_method(method: str, weights=None) -> str:
    """``"phonetic"`` or ``"network"`` for a method name (``METHODS``).

    ``auto`` is the phonetic estimator (phone recognition or transcript alignment ->
    visemes; measured better than the network on real speech for a whole file: pauses, /p b m/
    closure and open_jaw r, README "Speech to FAP"), without a transcript with the network's
    open_jaw blended in (``blends_network``), unless ``weights`` are given: those are the
    network's, so ``auto`` then means the network.
    """
    if method not in METHODS:
        raise ArgumentError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if method == "auto":
        return "network" if weights is not None else "phonetic"
    return method


def blends_network(method: str, text=None, weights=None) -> bool:
    """Whether ``method`` runs the network beside the phonetic estimator and blends its
    frames into open_jaw (``phonetic.autojaw``): ``auto`` without a transcript (measured better on
    real speech than either alone; with a transcript the alignment alone is best)."""
    return method == "auto" and text is None and weights is None


def blend_network(fps: float):
    """The network estimator whose frames ``auto`` combines: default weights, 16 kHz, with the
    viseme head (its PP probability adds /p b m/ closures: ``phonetic.NETWORK_PP_PROBABILITY``)."""
    return SpeechToFap(None, fps, True, audio.TARGET_RATE, detector=False)


def speech_to_fap(path_or_array, rate: int | None = None, *, method: str = "auto", text=None,
                  weights=None, fps=30.0, visemes: bool = True, progress: bool = False,
                  **kw) -> FapSequence:
    """Estimate a FAP stream from speech (one shot).

    Parameters
    ----------
    path_or_array : str, os.PathLike, file object, or array_like float (n,) / (n, channels)
        An audio file (anything fapkit.audio.open_audio reads) or samples (full scale +-1).
    rate : int, optional
        Sample rate of an array (required for arrays, ignored for files).
    method : {"auto", "phonetic", "network"}
        ``phonetic``: pocketsphinx phone recognition (or alignment of ``text``) -> visemes ->
        FAPs 3, 6, 7, 12, 13, the lip FAPs and FAP 1 (fapkit.speech.phonetic); ``network``: the
        paper's streaming network (``SpeechToFap``: FAPs 3, 6, 7, 12, 13 and FAP 1); ``auto``
        (default): see ``resolve_method``.
    text : str, optional
        What was said (US English), for the phonetic method: force-aligned instead of
        recognised.
    weights, **kw
        The network's (``SpeechToFap``); only with ``method="network"`` (or ``auto``).
    fps : float
        Output frame rate.
    visemes : bool
        Also emit FAP 1.
    progress : bool
        Progress bar on stderr (phonetic method).

    Returns
    -------
    FapSequence
        ``n`` frames at ``fps`` (one per complete block), FAPs in FAPU (and FAP 1).

    Raises
    ------
    FapkitError
        Bad audio (see audio.load_audio), a signal shorter than one block, an unknown method,
        or options of one method given to the other.
    TranscriptError
        An empty or non-English transcript.
    """
    blend = blends_network(method, text, weights)
    method = resolve_method(method, weights)
    if method == "phonetic":
        if kw:
            raise ArgumentError(f"speech_to_fap: {', '.join(sorted(kw))} only apply to "
                              "method='network'")
        from .phonetic import phonetic_to_fap
        net = blend_network(fps) if blend else None
        if isinstance(path_or_array, np.ndarray) or isinstance(path_or_array, (list, tuple)):
            return phonetic_to_fap(path_or_array, rate, fps=fps, text=text, progress=progress,
                                   visemes=visemes, network=net)
        x, _ = audio.load_audio(path_or_array)
        seq = phonetic_to_fap(x, audio.TARGET_RATE, fps=fps, text=text, progress=progress,
                              visemes=visemes, network=net)
        seq.name = audio_io.audio_name(path_or_array).rsplit("/", 1)[-1]
        return seq
    if text is not None:
        raise ArgumentError("speech_to_fap: text= needs method='phonetic' (or 'auto'); the network "
                          "does not use a transcript")
    if isinstance(path_or_array, np.ndarray) or isinstance(path_or_array, (list, tuple)):
        if rate is None:
            raise ArgumentError("speech_to_fap: pass rate= (Hz) with an array of samples")
        x = np.asarray(path_or_array)
        source = "<array>"
        x = audio.check_samples(audio_io.mix_to_mono(x), source=source)
        est = SpeechToFap(weights, fps, visemes, rate, **kw)
        name = "speech2fap"
    else:
        x, _ = audio.load_audio(path_or_array)
        source = audio_io.audio_name(path_or_array)
        est = SpeechToFap(weights, fps, visemes, audio.TARGET_RATE, **kw)
        name = source.rsplit("/", 1)[-1]
    a = est.feed_arrays(x)
    b = est.flush_arrays()
    if len(a[0]) + len(b[0]) == 0:
        raise FapkitError(f"{source}: audio shorter than one block of 1/{fps:g} s; nothing to "
                          "estimate")
    return sequence_from_arrays(np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]]),
                                np.concatenate([a[2], b[2]]), fps, visemes, name)
