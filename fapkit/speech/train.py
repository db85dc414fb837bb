"""Training of the speech-to-FAP network with torch (extra ``train``; paper sections 4-5).

Backpropagation (Adam on the mean squared error) of the 20-15-5 tanh network on targets
normalised to [-1, 1] and halved (section 4). Seeded and single-threaded, so a run with the
same corpus, seed and settings gives the same weights. The corpus is made by
``tools/make_speech_corpus.py`` (see corpus.py); utterances with split ``train`` train, split
``val`` (held-out sentences of the training voices, not the reported ``test`` ones) picks the
best epoch (``selection_entries``). A corpus made before the ``val`` split has none; it then
selects on ``test`` as fapkit did before, with a note in the log and ``meta["selection_split"]``
saying so (its ``test`` scores are then not independent of the selection).

Augmentation (seeded): each training utterance is also used once with a random gain
(-20..0 dB) and white noise 25-45 dB below its speech level, so the estimator tolerates
recording level and a noise floor that synthetic speech lacks; and, with ``speed_perturb``,
once per factor resampled so that it plays ``1 / factor`` times as long with formants and
pitch scaled by ``factor`` (speed perturbation; the phone times are scaled with it and the
targets recomputed). That imitates shorter and longer vocal tracts, i.e. more speakers than
the corpus's voices. With ``channel_augment`` the gain/noise copy also goes through a random
recording channel (``random_channel``): a spectral tilt and, each with probability 1/2, a
high-pass (60-300 Hz) and a low-pass (3.4-7.6 kHz) filter, level restored, since real
microphones and rooms colour speech in ways the synthetic voices never are.

Loss weights (optional, ``frame_weights``): frames labelled silence and the frame on either
side of a pause can weigh more in the MSE (``silence_weight``), and silence labels that the
block energy contradicts can be dropped from training (``silence_clean_db``). The default
(1, None) is the plain MSE, computed exactly as without the option.
"""
from __future__ import annotations

import datetime
import time

import numpy as np

from .._optional import import_optional
from ..errors import FapkitError
from . import corpus, features
from .features import FeatureExtractor, N_FEATURES
from .network import PAPER_HIDDEN, Network


#: Room responses drawn once per training run for ``real_augment``.
ROOMS = 48


def _torch():
    return import_optional("torch", "train", "training the speech network")


def random_channel(x: np.ndarray, rng: np.random.Generator, rate: int = 16000) -> np.ndarray:
    """``x`` through a random recording channel (module doc); float64 (n,), same RMS."""
    from scipy import signal

    y = signal.lfilter([1.0, -rng.uniform(-0.4, 0.6)], [1.0], x.astype(np.float64))  # tilt
    if rng.random() < 0.5:
        y = signal.sosfilt(signal.butter(2, rng.uniform(60, 300), "highpass", fs=rate,
                                         output="sos"), y)
    if rng.random() < 0.5:
        y = signal.sosfilt(signal.butter(4, rng.uniform(3400, 7600), "lowpass", fs=rate,
                                         output="sos"), y)
    rms_x = np.sqrt(np.mean(x.astype(np.float64) ** 2))
    rms_y = np.sqrt(np.mean(y ** 2))
    return y * (rms_x / rms_y) if rms_y > 0 else y


def pink_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS pink (1/f) noise, float64 (n,) (a 3-pole/3-zero approximation of 1/f)."""
    from scipy import signal

    y = signal.lfilter([0.049922035, -0.095993537, 0.050612699, -0.004408786],
                       [1.0, -2.494956002, 2.017265875, -0.522189400], rng.standard_normal(n))
    return y / (np.std(y) + 1e-20)


def background_noise(n: int, rng: np.random.Generator, rate: int = 16000) -> np.ndarray:
    """A random steady background, unit RMS, float64 (n,): white, pink (room), brown (fan,
    traffic rumble) or mains hum (50/60 Hz and harmonics to about 500 Hz) under pink."""
    from scipy import signal

    kind = rng.integers(4)
    if kind == 0:
        y = rng.standard_normal(n)
    elif kind == 1:
        y = pink_noise(n, rng)
    elif kind == 2:
        y = signal.lfilter([1.0], [1.0, -0.995], rng.standard_normal(n))
        y = signal.sosfilt(signal.butter(2, 40, "highpass", fs=rate, output="sos"), y)
    else:
        f0 = float(rng.choice([50.0, 60.0]))
        t = np.arange(n) / rate
        y = sum(rng.uniform(0.2, 1.0) / (k + 1) * np.sin(2 * np.pi * f0 * (k + 1) * t
                                                          + rng.uniform(0, 2 * np.pi))
                for k in range(int(500 // f0)))
        y = y / (np.std(y) + 1e-20) + 0.1 * pink_noise(n, rng)
    return y / (np.std(y) + 1e-20)


def room_impulse_response(rng: np.random.Generator, rate: int = 16000) -> np.ndarray:
    """A random room response, float64 (m,), direct sound at sample 0, peak 1.

    With pyroomacoustics (MIT; a development/training tool, never needed to run fapkit) an
    image-method shoebox room (3-9 x 3-7 x 2.4-3.5 m, RT60 0.2-0.9 s, random source and
    microphone); without it fapkit's own approximation: a direct impulse plus exponentially
    decaying noise with the same RT60 range and a direct-to-reverberant ratio of -3..+9 dB.
    """
    rt60 = rng.uniform(0.2, 0.9)
    try:
        import pyroomacoustics as pra
    except ImportError:
        pra = None
    if pra is not None:
        dims = np.array([rng.uniform(3, 9), rng.uniform(3, 7), rng.uniform(2.4, 3.5)])
        try:
            e_abs, order = pra.inverse_sabine(rt60, dims)
            room = pra.ShoeBox(dims, fs=rate, materials=pra.Material(e_abs),
                               max_order=int(min(order, 10)))
            src = np.r_[rng.uniform(0.5, dims[0] - 0.5), rng.uniform(0.5, dims[1] - 0.5), 1.6]
            mic = np.r_[rng.uniform(0.5, dims[0] - 0.5), rng.uniform(0.5, dims[1] - 0.5), 1.2]
            room.add_source(src)
            room.add_microphone(mic)
            room.compute_rir()
            h = np.asarray(room.rir[0][0], np.float64)
            h = h[int(np.argmax(np.abs(h))):]           # the direct sound at sample 0
            return h / np.max(np.abs(h))
        except ValueError:                              # a room too dead for the absorption
            pass
    m = int(rt60 * rate)
    t = np.arange(m) / rate
    tail = rng.standard_normal(m) * np.exp(-6.9 * t / rt60)       # -60 dB at RT60
    drr_db = rng.uniform(-3, 9)
    tail *= 10 ** (-drr_db / 20) / np.sqrt(np.sum(tail[1:] ** 2) + 1e-20)
    tail[0] = 1.0
    return tail / np.max(np.abs(tail))


def codec_round_trip(x: np.ndarray, codec: str, bitrate: int, rate: int = 16000) -> np.ndarray:
    """``x`` encoded and decoded by PyAV (``codec`` "mp3" at 16 kHz or "opus" at 48 kHz),
    re-aligned to the input by cross-correlation; float64 (n,)."""
    import io

    from scipy import signal

    av = import_optional("av", "video", "lossy-codec augmentation (PyAV)")
    enc_rate = rate if codec == "mp3" else 48000
    y = x if enc_rate == rate else signal.resample_poly(x, enc_rate // rate, 1)
    buf = io.BytesIO()
    with av.open(buf, "w", format="mp3" if codec == "mp3" else "ogg") as c:
        st = c.add_stream("mp3" if codec == "mp3" else "libopus", rate=enc_rate)
        st.bit_rate = int(bitrate)
        st.layout = "mono"
        fr = av.AudioFrame.from_ndarray(np.clip(y, -1, 1).astype(np.float32)[None, :],
                                        format="flt", layout="mono")
        fr.sample_rate = enc_rate
        for pkt in st.encode(fr):
            c.mux(pkt)
        for pkt in st.encode(None):
            c.mux(pkt)
    buf.seek(0)
    with av.open(buf) as d:
        out = np.concatenate([f.to_ndarray().reshape(-1) for f in d.decode(audio=0)])
    out = out.astype(np.float64)
    if enc_rate != rate:
        out = signal.resample_poly(out, 1, enc_rate // rate)
    # encoder delay: the lag (0..100 ms) that lines the decoded signal up with the input
    m = min(len(x), 4 * rate)
    look = int(0.1 * rate)
    if len(out) >= m + look and np.any(x[:m]):
        cc = signal.correlate(out[:m + look], x[:m], mode="valid")
        out = out[int(np.argmax(cc)):]
    out = out[:len(x)]
    return np.concatenate([out, np.zeros(len(x) - len(out))]) if len(out) < len(x) else out


def recording_condition(x: np.ndarray, rng: np.random.Generator, rate: int = 16000,
                        rooms=None) -> np.ndarray:
    """``x`` as a random real recording would give it (module doc, ``real_augment``):
    with probability 1/2 a room (``room_impulse_response``), always a steady background
    (``background_noise``) at 5-45 dB under the speech, a random level (peak -40..0 dBFS),
    with probability 1/3 an MP3 (24-64 kbit/s) or Opus (12-32 kbit/s) round trip; float32 (n,).
    The phone timings do not move (the room response starts with the direct sound).
    ``rooms``: a list of responses to draw from instead of making one (faster)."""
    from scipy import signal

    y = x.astype(np.float64)
    level = np.sqrt(np.mean(y ** 2)) + 1e-12
    if rng.random() < 0.5:
        h = rooms[rng.integers(len(rooms))] if rooms else room_impulse_response(rng, rate)
        y = signal.fftconvolve(y, h)[:len(x)]
        y *= level / (np.sqrt(np.mean(y ** 2)) + 1e-12)
    y = y + background_noise(len(y), rng, rate) * level * 10 ** (-rng.uniform(5, 45) / 20)
    y *= 10 ** (rng.uniform(-40, 0) / 20) / (np.max(np.abs(y)) + 1e-12)
    if rng.random() < 1 / 3:
        if rng.random() < 0.5:
            y = codec_round_trip(y, "mp3", int(rng.choice([24000, 32000, 48000, 64000])), rate)
        else:
            y = codec_round_trip(y, "opus", int(rng.choice([12000, 16000, 24000, 32000])), rate)
    return y.astype(np.float32)


def augment(x: np.ndarray, rng: np.random.Generator, channel: bool = False) -> np.ndarray:
    """Random gain and white noise, and with ``channel`` a random recording channel first
    (module doc); float32 (n,)."""
    if channel:
        x = random_channel(x, rng)
    gain = 10 ** (rng.uniform(-20, 0) / 20)
    level = np.sqrt(np.mean(x.astype(np.float64) ** 2) + 1e-12)
    snr_db = rng.uniform(25, 45)
    noise = rng.standard_normal(len(x)) * level * 10 ** (-snr_db / 20)
    return (gain * (x + noise)).astype(np.float32)


def utterance_features(x: np.ndarray, fps: float = 30.0) -> dict:
    """Block features of one utterance as the estimator computes them (fresh state)."""
    return FeatureExtractor(fps).feed(x)


def stack_context(z: np.ndarray, past: int, future: int) -> np.ndarray:
    """Stack neighbouring blocks, edges repeated as in the estimator: (n, 11) -> (n, 11 * (1 + past + future))."""
    n = len(z)
    idx = np.arange(n)
    return np.concatenate([z[np.clip(idx + o, 0, n - 1)] for o in range(-past, future + 1)], axis=1)


def speed_perturbed(corpus_dir, entry, x, factor: float, fps: float = 30.0, tg=None) -> tuple:
    """(samples float32, targets dict) of an utterance played at ``factor`` (module doc).

    With phone timings (``<id>.segs``) the targets are recomputed from the scaled times;
    without (labels from the phonetic estimator) the target frames ``tg`` are resampled on
    the stretched time axis (FAPs linearly, visemes and silence by the nearest frame)."""
    from fractions import Fraction
    from pathlib import Path

    from scipy import signal

    fr = Fraction(factor).limit_denominator(50)
    y = signal.resample_poly(x.astype(np.float64), fr.denominator, fr.numerator).astype(np.float32)
    stretch = fr.denominator / fr.numerator
    segs = Path(corpus_dir) / f"{entry['id']}.segs"
    if segs.exists() or tg is None:
        phones = corpus.read_festival_segs(segs)
        phones = [(a * stretch, b * stretch, p) for a, b, p in phones]
        return y, corpus.targets_for(phones, len(y), fps)
    n = corpus.n_blocks(len(y), fps)
    b = features.block_boundaries(0, n, fps, 16000)
    t = 0.5 * (b[:-1] + b[1:]) / 16000.0 / stretch       # the same instants in the original
    src = np.asarray(tg["times"], np.float64)
    fap = np.stack([np.interp(t, src, tg["fap"][:, k]) for k in range(tg["fap"].shape[1])], 1)
    near = np.clip(np.rint(np.interp(t, src, np.arange(len(src)))).astype(np.int64), 0,
                   len(src) - 1)
    return y, {"fap": fap.astype(np.float32), "viseme": tg["viseme"][near],
               "silent": tg["silent"][near], "times": t * stretch, "fps": np.float64(fps)}


def build_dataset(corpus_dir, entries, fps=30.0, augment_seed=None, key="inputs",
                  speed_perturb=(), targets="phones", channel_augment: bool = False,
                  real_augment: int = 0) -> list:
    """[(inputs (n, 11) float64, targets (n, 5) float32, silent (n,) bool, viseme (n,) int)]
    per utterance (and per augmented copy, see the module doc)."""
    rng = np.random.default_rng(augment_seed) if augment_seed is not None else None
    rooms = None
    if rng is not None and real_augment:
        # a bank of rooms from its own generator, so the other draws do not depend on
        # whether pyroomacoustics is installed
        room_rng = np.random.default_rng([augment_seed, 1])
        rooms = [room_impulse_response(room_rng) for _ in range(ROOMS)]
    out = []
    for e in entries:
        x, tg = corpus.load_utterance(corpus_dir, e, fps, targets)
        for factor in speed_perturb:
            y, tgy = speed_perturbed(corpus_dir, e, x, factor, fps, tg)
            out.append((utterance_features(y, fps)[key], tgy["fap"], tgy["silent"], tgy["viseme"]))
        out.append((utterance_features(x, fps)[key], tg["fap"], tg["silent"], tg["viseme"]))
        if rng is not None:
            out.append((utterance_features(augment(x, rng, channel_augment), fps)[key],
                        tg["fap"], tg["silent"],
                        tg["viseme"]))
            for _ in range(real_augment):
                y = x if not channel_augment else random_channel(x, rng).astype(np.float32)
                out.append((utterance_features(recording_condition(y, rng, rooms=rooms), fps)[key],
                            tg["fap"], tg["silent"], tg["viseme"]))
    return out


def frame_weights(silent: np.ndarray, rel_db: np.ndarray, silence_weight: float = 1.0,
                  clean_db=None) -> np.ndarray:
    """Per-frame weights of the FAP training loss.

    Frames labelled silence, and the frame on either side of each pause, get
    ``silence_weight``; every other frame 1. With ``clean_db``, a frame labelled silence
    whose block energy is within ``clean_db`` dB of the running speech peak is taken for
    speech the labels missed (as the pocketsphinx alignments of the older corpus did):
    weight 0, and it counts as speech for the neighbour rule. Training only; the evaluation
    reference is never changed.

    Parameters
    ----------
    silent : ndarray, bool (n,)
        Frame labelled silence by the phone timings.
    rel_db : ndarray, float64 (n,)
        Block energy minus the running peak, dB (column 0 of the network inputs).
    silence_weight : float
        Weight of silence frames and of the frames next to a pause (1 = unweighted).
    clean_db : float or None
        Energy margin below the peak, dB, above which a silence label is dropped; None
        keeps every label.

    Returns
    -------
    ndarray, float32 (n,)
        Weights, >= 0.
    """
    silent = np.asarray(silent, bool)
    w = np.ones(len(silent), np.float32)
    if clean_db is not None:
        doubtful = silent & (np.asarray(rel_db, np.float64) > -float(clean_db))
        silent = silent & ~doubtful
    else:
        doubtful = np.zeros_like(silent)
    near = silent.copy()
    near[1:] |= silent[:-1]
    near[:-1] |= silent[1:]
    w[near] = silence_weight
    w[doubtful] = 0.0
    return w


def selection_entries(entries, log=print) -> tuple:
    """The utterances that select the epoch: (split name, entries).

    Split ``val`` when the corpus has one; otherwise (a corpus made before it) ``test``, with a
    note through ``log``.

    Parameters
    ----------
    entries : list of dict
        ``corpus.json`` entries (each with a ``split``).
    log : callable
        Takes the note (one line).

    Returns
    -------
    (str, list of dict)
        "val" or "test", and its entries in corpus order.
    """
    va = [e for e in entries if e["split"] == "val"]
    if va:
        return "val", va
    log("note: the corpus has no 'val' split (made before it); selecting the epoch on 'test', "
        "so its test scores are not independent of that choice")
    return "test", [e for e in entries if e["split"] == "test"]


def train(corpus_dir, *, past: int = 0, future: int = 0, hidden=PAPER_HIDDEN, epochs: int = 40,
          seed: int = 0, lr: float = 3e-3, batch: int = 256, fps: float = 30.0,
          augment_data: bool = True, input_kind: str = "lpc", weight_decay: float = 0.0,
          speed_perturb=(0.9, 1.1), viseme_hidden=(24,), targets: str = "phones",
          silence_weight: float = 1.0, silence_clean_db=None, channel_augment: bool = False,
          real_augment: int = 0, bilabial_closure: float = 0.0, pause_tau=None, init=None,
          labels_dir=None,
          log=print) -> Network:
    """Train a network on a corpus directory; returns the ``Network`` of the best epoch on the
    ``val`` split (``selection_entries``; ``test`` for a corpus without one).

    Parameters
    ----------
    corpus_dir : str or Path
        A corpus (``corpus.json``) or a folder of recordings, optionally with ``<name>.txt``
        transcripts: those are labelled first (corpus.label_folder) into ``labels_dir``
        (default: ``fapkit-labels`` inside the folder).
    past, future : int
        Context blocks (0, 0 = the paper's 11 inputs).
    hidden : tuple of int
        Hidden layer sizes (paper: 20, 15).
    input_kind : "lpc" (paper) or "reflection" (see network.Network).
    weight_decay : float
        Adam weight decay (L2), 0 in the paper's configuration.
    speed_perturb : tuple of float
        Speed-perturbation factors for extra training copies (module doc); () for none.
    channel_augment : bool
        Pass the gain/noise copy through a random recording channel too (``random_channel``).
    real_augment : int
        Extra copies of every training utterance through a random real recording condition
        each (``recording_condition``: room, background noise, level, lossy codec).
    bilabial_closure : float
        Stored in ``meta``: at run time open_jaw is scaled by ``1 - bilabial_closure * P(PP)``
        from the viseme head (postprocess.bilabial_closure); 0 = off. Not used in training.
    init : None, str, Path or Network
        Start the FAP layers from these weights (``load_network``; e.g. "context", trained on
        synthetic voices) instead of at random, with their input standardisation: fine-tuning.
        Context, input kind and hidden sizes must match.
    pause_tau : float or None
        Stored in ``meta``: the pause decay time constant SpeechToFap uses with these weights
        (None: its default). Not used in training.
    viseme_hidden : tuple of int
        Hidden layers of the viseme classifier head (15 classes, cross-entropy on the
        frame's viseme from the phone timings); () for none (FAP 1 then comes from the
        nearest viseme targets, visemes.fap1_from_mouth).
    targets : "phones" or "video"
        "video": train on the utterances that have FAPs estimated from a marker video of
        their targets (the paper's route; no speed perturbation, which would need phone
        targets); validation (epoch selection) stays on the phone-derived targets.
    silence_weight : float
        Loss weight of training frames labelled silence and of the frames next to a pause
        (``frame_weights``); 1 (default) is the plain mean squared error, bit for bit.
    silence_clean_db : float or None
        Drop (weight 0) training silence labels whose block energy is within this many dB
        of the running peak (``frame_weights``); None (default) keeps all. Validation and
        evaluation references are unchanged.
    epochs, seed, lr, batch : training settings.
    """
    torch = _torch()
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    from pathlib import Path

    if not (Path(corpus_dir) / "corpus.json").exists():
        corpus_dir = corpus.label_folder(corpus_dir, labels_dir or Path(corpus_dir) / "fapkit-labels",
                                         fps, log)
    entries = corpus.read_index(corpus_dir)
    tr = [e for e in entries if e["split"] == "train"]
    if targets == "video":
        tr = [e for e in tr if e.get("video_targets")]
        if not tr:
            raise FapkitError(f"{corpus_dir}: no utterance has video targets "
                              "(tools/make_speech_corpus.py makes them, its video-targets option)")
        speed_perturb = ()
    selection, va = selection_entries(entries, log)
    if not va:
        raise FapkitError(f"{corpus_dir}: no 'val' or 'test' utterances to select the epoch on")
    t0 = time.time()
    key = Network([], [], np.zeros(0), np.zeros(0), input_kind=input_kind).feature_key
    dtr = build_dataset(corpus_dir, tr, fps, seed if augment_data else None, key,
                        tuple(speed_perturb) if augment_data else (), targets,
                        channel_augment and augment_data, real_augment if augment_data else 0)
    dva = build_dataset(corpus_dir, va, fps, None, key)
    raw = np.concatenate([d[0] for d in dtr])
    mean, std = raw.mean(axis=0), raw.std(axis=0) + 1e-9
    start = None
    if init is not None:
        from .network import load_network

        start = load_network(init)
        shapes = [W.shape[1] for W in start.weights[:-1]]
        if ((start.past, start.future, start.input_kind, tuple(shapes))
                != (past, future, input_kind, tuple(hidden))):
            raise FapkitError(f"start weights have context ({start.past}, {start.future}), "
                              f"inputs {start.input_kind}, hidden {shapes}; this run asks for "
                              f"({past}, {future}), {input_kind}, {list(hidden)}")
        mean, std = start.mean, start.std           # the inputs as the start network saw them
    def assemble(ds):
        X = np.concatenate([stack_context((d[0] - mean) / std, past, future) for d in ds])
        Y = np.concatenate([d[1] for d in ds]) / 2.0     # halved targets (section 4)
        V = np.concatenate([d[3] for d in ds]).astype(np.int64)
        return (torch.tensor(X, dtype=torch.float32), torch.tensor(Y, dtype=torch.float32),
                torch.tensor(V))
    Xtr, Ytr, Vtr = assemble(dtr)
    weighted = silence_weight != 1.0 or silence_clean_db is not None
    if weighted:
        Wtr = torch.tensor(np.concatenate([frame_weights(d[2], d[0][:, 0], silence_weight,
                                                         silence_clean_db) for d in dtr]))
        log(f"loss weights: silence {silence_weight}, cleaning {silence_clean_db} dB, "
            f"{int((Wtr == 0).sum())} frames dropped, mean weight {float(Wtr.mean()):.3f}")
    Xva, Yva, Vva = assemble(dva)
    log(f"data: {len(Xtr)} training frames ({len(tr)} utterances, {len(dtr)} with augmentation), "
        f"{len(Xva)} validation frames (split {selection!r}, {len(va)} utterances), "
        f"{time.time() - t0:.1f} s")
    sizes = [Xtr.shape[1], *hidden, Ytr.shape[1]]
    layers = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.Tanh()]
    model = torch.nn.Sequential(*layers)
    if start is not None:
        with torch.no_grad():
            for lin, W, b in zip([m for m in model if isinstance(m, torch.nn.Linear)],
                                 start.weights, start.biases):
                lin.weight.copy_(torch.tensor(W.T, dtype=torch.float32))
                lin.bias.copy_(torch.tensor(b, dtype=torch.float32))
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    gen = torch.Generator().manual_seed(seed)
    best, best_state = np.inf, None
    for ep in range(epochs):
        model.train()
        perm = torch.randperm(len(Xtr), generator=gen)
        for i in range(0, len(Xtr), batch):
            j = perm[i:i + batch]
            opt.zero_grad()
            if weighted:
                w = Wtr[j]
                per = torch.mean((model(Xtr[j]) - Ytr[j]) ** 2, dim=1)
                loss = torch.sum(w * per) / torch.clamp(torch.sum(w), min=1e-6)
            else:
                loss = torch.mean((model(Xtr[j]) - Ytr[j]) ** 2)
            loss.backward()
            opt.step()
        sched.step()
        model.eval()
        with torch.no_grad():
            v = float(torch.mean((model(Xva) - Yva) ** 2))
            jaw_r = float(np.corrcoef(model(Xva)[:, 0].numpy(), Yva[:, 0].numpy())[0, 1])
        if v < best:
            best = v
            best_state = {k: t.detach().clone() for k, t in model.state_dict().items()}
        log(f"epoch {ep + 1:3d}  val mse {v:.5f}  open_jaw r {jaw_r:.3f}")
    model.load_state_dict(best_state)
    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    vis_w, vis_b = [], []
    if viseme_hidden:
        vis_w, vis_b, acc = _train_viseme_head(torch, Xtr, Vtr, Xva, Vva, viseme_hidden,
                                               max(1, epochs // 2), seed, lr, batch, log)
    voices = sorted({e.get("voice", e.get("speaker", "?")) for e in tr})
    meta = {"trained": datetime.date.today().isoformat(), "seed": seed, "epochs": epochs,
            "lr": lr, "batch": batch, "hidden": list(hidden), "context": [past, future],
            "fps": fps, "voices": voices, "train_frames": int(len(Xtr)),
            "val_frames": int(len(Xva)), "val_mse_halved": best, "selection_split": selection,
            "augment": augment_data, "n_features": N_FEATURES,
            "input_kind": input_kind, "weight_decay": weight_decay,
            "speed_perturb": list(speed_perturb) if augment_data else [],
            "channel_augment": bool(channel_augment and augment_data),
            "real_augment": int(real_augment) if augment_data else 0,
            "bilabial_closure": float(bilabial_closure),
            "pause_tau": None if pause_tau is None else float(pause_tau),
            "init": None if init is None else str(init),
            "viseme_head": list(viseme_hidden), "targets": targets,
            "silence_weight": silence_weight, "silence_clean_db": silence_clean_db,
            "viseme_val_accuracy": acc if viseme_hidden else None}
    return Network([m.weight.detach().double().numpy().T.copy() for m in lin],
                   [m.bias.detach().double().numpy().copy() for m in lin], mean, std,
                   past, future, meta, input_kind, vis_w, vis_b)


def _train_viseme_head(torch, Xtr, Vtr, Xva, Vva, hidden, epochs, seed, lr, batch, log):
    """Train the viseme classifier on the same stacked inputs; returns weights, biases and
    the validation accuracy of the best epoch."""
    from .visemes import N_VISEMES

    torch.manual_seed(seed + 1)
    sizes = [Xtr.shape[1], *hidden, N_VISEMES]
    layers = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.Tanh()]
    head = torch.nn.Sequential(*layers[:-1])                 # logits: no tanh at the end
    opt = torch.optim.Adam(head.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed + 1)
    loss_fn = torch.nn.CrossEntropyLoss()
    best, best_state = -1.0, None
    for ep in range(epochs):
        head.train()
        perm = torch.randperm(len(Xtr), generator=gen)
        for i in range(0, len(Xtr), batch):
            j = perm[i:i + batch]
            opt.zero_grad()
            loss = loss_fn(head(Xtr[j]), Vtr[j])
            loss.backward()
            opt.step()
        head.eval()
        with torch.no_grad():
            acc = float((head(Xva).argmax(dim=1) == Vva).float().mean())
        if acc > best:
            best = acc
            best_state = {k: t.detach().clone() for k, t in head.state_dict().items()}
        log(f"viseme head epoch {ep + 1:3d}  val accuracy {acc:.3f}")
    head.load_state_dict(best_state)
    lin = [m for m in head if isinstance(m, torch.nn.Linear)]
    return ([m.weight.detach().double().numpy().T.copy() for m in lin],
            [m.bias.detach().double().numpy().copy() for m in lin], best)
