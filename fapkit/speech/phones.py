"""Phone segments from speech with pocketsphinx: recognition (no transcript) and forced alignment.

pocketsphinx 5.1.1 (BSD-2) and the US English model its wheel carries (``model/en-us``: the
acoustic model, ``cmudict-en-us.dict``, the word trigram ``en-us.lm.bin`` and the phone
language model ``en-us-phone.lm.bin``) work offline. Two ways to phones without a transcript:

* ``"allphone"``: phone-loop decoding with the phone language model (context-independent
  phones, pocketsphinx's ``allphone`` search). One pass; what Rhubarb Lip Sync does.
* ``"words"``: word recognition with the trigram and dictionary, then the recognised words
  force-aligned (``set_alignment`` on the hypothesis) to get their phones. Two passes.

``tools/compare_phonetic.py`` measures both on real speech (module ``phonetic`` says which one
``phonetic_to_fap`` uses and why). With a transcript, ``Recogniser.align`` force-aligns the
words (``set_align_text``, then the phone-level second pass); words missing from the
dictionary are added with the pronunciation ``lts.spell`` gives.

Segments are ``(start_s, end_s, phone)`` tuples, as corpus.read_htk_lab and
visemes.phones_to_visemes use them: seconds from the start of the audio passed in (plus
``offset``), lower-case ARPAbet without stress digits as visemes.PHONE_VISEMES knows them;
silence and pocketsphinx's noise fillers (``+NSN+``, ``+SPN+``, ``+BREATH+`` ...) are ``sil``
(the mouth is neutral on a breath or a noise). pocketsphinx works at 100 frames per second, so
times are multiples of 10 ms.
"""
from __future__ import annotations

import os
import re

import numpy as np

from ..errors import ArgumentError, FapkitError, MissingDependencyError

#: pocketsphinx's frame rate (frames per second; its ``frate`` default, 10 ms frames).
FRAME_RATE = 100
#: Sample rate of pocketsphinx's bundled acoustic model.
RATE = 16000

#: Decoder settings per method: pocketsphinx's defaults except where measured on real speech
#: (tools/compare_phonetic.py; the module ``phonetic`` names the figures). ``lw`` is the
#: language-model weight of the phone loop (pocketsphinx's default 6.5 is for words).
SETTINGS = {
    "allphone": {"lw": 2.0, "beam": 1e-20, "pbeam": 1e-20},
    "words": {},
    "align": {"beam": 1e-80, "wbeam": 1e-60, "pbeam": 1e-80},   # wide: fewer rejections
}

#: Bilabials in the phone loop: every n-gram of pocketsphinx's phone LM whose history holds M, B
#: or P is made this much likelier (log10 added to its probability), so a path through a
#: bilabial costs less. The loop hears a real /m/ as /n/, /b/ as /v/ or /dh/ (at the reference
#: /p b m/ centres of Drascula train, 898: m 220, b 139, n 138, p 77, sil 71, v 46, th 38 ...),
#: and a closure missed is what users see first. Measured (tools/eval_speech.py measures; auto;
#: /p b m/ closed, open_jaw r, pauses, non-bilabial phones with the lips closed), Drascula
#: train: none 59.8 % / 0.808 / 93.6 % / 13.7 %, 0.5: 69.9 % / 0.806 / 93.6 % / 17.2 %, **1.0: 78.7 %
#: / 0.802 / 93.5 % / 22.1 %**; val: none 69.6 % / 0.842 / 95.6 % / 13.6 %, 1.0: 83.7 % / 0.831 /
#: 94.5 % / 21.8 %. Raising instead the n-grams that *end* in a bilabial barely changes what the
#: loop hears (val 70.7 % at 1.0, 2.0 and 3.0): the history is where the loop feels it.
BILABIAL_BOOST = 1.0
BILABIALS = ("M", "B", "P")

#: An alignment whose acoustic score falls this far below the free phone loop's on the same
#: audio, per 10 ms frame of aligned speech, does not fit it (logmath units, base 1.0001).
#: Measured on 40 real_train clips (Drascula, tools/compare_phonetic.py era): the right
#: transcript -23..+1, another clip's transcript -17 once, otherwise -33..-151 or rejected.
MISFIT = 28.0

_WORD = re.compile(r"[a-z']+")


def _model_path() -> str:
    try:
        from pocketsphinx import get_model_path
    except ImportError as exc:  # pragma: no cover - pocketsphinx is a core dependency
        raise MissingDependencyError("the phonetic speech estimator needs pocketsphinx "
                                     "(pip install pocketsphinx)") from exc
    return os.path.join(get_model_path(), "en-us")


def normalise_phone(name: str) -> str:
    """pocketsphinx phone name -> fapkit's: lower case, no stress digit, fillers -> ``sil``."""
    p = name.strip().lower().rstrip("012")
    if p.startswith("+") or p.startswith("<") or p in ("sil", "[noise]", "[laugh]", ""):
        return "sil"
    return p


def to_pcm16(samples16) -> np.ndarray:
    """float (n,) full scale +-1 (or int16) at 16 kHz -> contiguous int16 (n,)."""
    x = np.asarray(samples16)
    if x.dtype == np.int16:
        return np.ascontiguousarray(x)
    return np.ascontiguousarray(np.rint(np.clip(x, -1.0, 32767 / 32768) * 32768).astype(np.int16))


def merge(segments) -> list:
    """Join neighbouring segments of the same phone (adjacent silences and fillers)."""
    out = []
    for a, b, p in segments:
        if out and out[-1][2] == p and abs(out[-1][1] - a) < 1e-9:
            out[-1] = (out[-1][0], b, p)
        else:
            out.append((a, b, p))
    return out


class Recogniser:
    """pocketsphinx decoders for phone recognition and alignment, made once and reused.

    Parameters
    ----------
    method : {"allphone", "words"}
        How ``phones`` recognises without a transcript (module doc).
    **settings
        pocketsphinx decoder options (``beam``, ``pbeam``, ``ds``, ``topn``, ``lw`` ...)
        that override ``SETTINGS[method]`` for recognition.

    Decoders are made on first use (the word trigram takes about 0.8 s to load, the phone
    loop about 0.2 s), so an aligner that never recognises pays for neither.
    """

    def __init__(self, method: str = "allphone", **settings):
        if method not in ("allphone", "words"):
            raise ArgumentError(f"phone recognition method {method!r}: expected 'allphone' or 'words'")
        self.method = method
        self.settings = {**SETTINGS[method], **settings}
        self._rec = None
        self._ali = None
        self._plain = None             # the phone loop without the bilabial bias (_loop_score)
        self._added = set()
        self._cmn0 = {}
        self.last_fit = None           # alignment score minus the phone loop's (per frame)

    # ------------------------------------------------------------------ decoders
    def _decoder(self, **kw):
        from pocketsphinx import Decoder
        d = Decoder(samprate=RATE, loglevel="FATAL", **kw)
        cmn = d.get_cmn()
        # pocketsphinx decodes its very first utterance differently from every later one
        # (measured: the same audio gives other phones the first time only); a short warm-up
        # makes every stretch decode as it would anywhere in a file
        d.start_utt()
        warm = np.random.default_rng(0).integers(-64, 64, RATE // 2).astype(np.int16)
        d.process_raw(warm.tobytes(), full_utt=True)
        d.end_utt()
        d.set_cmn(cmn)
        self._cmn0[id(d)] = (d, cmn)
        return d

    def reset(self) -> None:
        """Start a new file: a fresh phone-loop decoder (16 ms: it needs no dictionary) and the
        start-up cepstral mean for the others. pocketsphinx carries state from one utterance
        to the next (the live CMN and more: measured, the same audio gives other phones after
        another file), so without this a file's phones would depend on the files before it."""
        if self.method == "allphone" and self._rec is not None:
            self._cmn0.pop(id(self._rec), None)
            self._rec = None
        if self._plain is not None:
            self._cmn0.pop(id(self._plain), None)
            self._plain = None
        for d, cmn in self._cmn0.values():
            d.set_cmn(cmn)

    @property
    def recogniser(self):
        if self._rec is None:
            m = _model_path()
            if self.method == "allphone":
                self._rec = self._phone_loop(BILABIAL_BOOST, **self.settings)
            else:
                self._rec = self._decoder(**self.settings)
        return self._rec

    def _phone_loop(self, boost: float, **settings):
        """A phone-loop decoder on pocketsphinx's phone LM, bilabials boosted (``BILABIAL_BOOST``)."""
        lm = os.path.join(_model_path(), "en-us-phone.lm.bin")
        if boost:
            lm = _boosted_lm_file(lm, boost)
        return self._decoder(allphone=lm, lm=None, dict=None, backtrace=False, bestpath=False,
                             **settings)

    @property
    def aligner(self):
        if self._ali is None:
            self._ali = self._decoder(bestpath=False, **SETTINGS["align"])
        return self._ali

    # ------------------------------------------------------------------ recognition
    def phones(self, pcm16, offset: float = 0.0) -> list:
        """Recognise the phones of one stretch of speech (no transcript).

        Parameters
        ----------
        pcm16 : ndarray, int16 (n,) at 16 kHz (or float, full scale +-1)
        offset : float
            Seconds added to every time (the stretch's place in the file).

        Returns
        -------
        list of (start_s, end_s, phone)
            Covering the stretch; ``sil`` where nothing was recognised.
        """
        pcm = to_pcm16(pcm16)
        n = len(pcm) / RATE
        if len(pcm) < RATE // FRAME_RATE * 3:
            return [(offset, offset + n, "sil")] if len(pcm) else []
        if self.method == "allphone":
            segs = self._decode_allphone(pcm)
        else:
            segs = self._decode_words(pcm)
        return _cover(segs, n, offset)

    def _decode_allphone(self, pcm) -> list:
        d = self.recogniser
        d.start_utt()
        d.process_raw(pcm.tobytes(), full_utt=True)
        d.end_utt()
        return [(s.start_frame / FRAME_RATE, (s.end_frame + 1) / FRAME_RATE, normalise_phone(s.word))
                for s in d.seg()]

    def words(self, pcm16) -> str:
        """Word recognition (trigram + dictionary) of one stretch: the hypothesis text."""
        d = self._words_decoder()
        d.start_utt()
        d.process_raw(to_pcm16(pcm16).tobytes(), full_utt=True)
        d.end_utt()
        hyp = d.hyp()
        return "" if hyp is None else hyp.hypstr

    def _words_decoder(self):
        if self.method == "words":
            return self.recogniser
        if getattr(self, "_wrec", None) is None:
            self._wrec = self._decoder(**SETTINGS["words"])
        return self._wrec

    def _decode_words(self, pcm) -> list:
        d = self.recogniser
        d.start_utt()
        d.process_raw(pcm.tobytes(), full_utt=True)
        d.end_utt()
        hyp = d.hyp()
        if hyp is None or not hyp.hypstr.strip():
            return []
        try:
            d.set_alignment()        # align the hypothesis' phones (pocketsphinx's second pass)
            d.start_utt()
            d.process_raw(pcm.tobytes(), full_utt=True)
            d.end_utt()
            segs = _alignment_phones(d.get_alignment())
        except RuntimeError:
            # the hypothesis cannot be aligned: fall back to its word segments as silence/speech
            segs = []
        finally:
            d.activate_search()
        return segs

    # ------------------------------------------------------------------ alignment
    def add_words(self, words) -> None:
        """Put words missing from the dictionary into the aligner's, spelled by ``lts.spell``."""
        from . import lts
        d = self.aligner
        new = [w for w in dict.fromkeys(words) if w not in self._added and d.lookup_word(w) is None]
        for i, w in enumerate(new):
            d.add_word(w, " ".join(lts.spell(w)).upper(), update=i == len(new) - 1)
            self._added.add(w)

    def align(self, pcm16, words, offset: float = 0.0):
        """Force-align ``words`` to one stretch of speech.

        Parameters
        ----------
        pcm16 : ndarray, int16 (n,) at 16 kHz (or float)
        words : list of str
            Lower-case words (``transcript_words``); missing ones are spelled by ``lts``.
        offset : float

        Returns
        -------
        list of (start_s, end_s, phone), or None when pocketsphinx finds no alignment (the
        words do not fit the audio).
        """
        pcm = to_pcm16(pcm16)
        n = len(pcm) / RATE
        if not words:
            return [(offset, offset + n, "sil")] if len(pcm) else []
        self.add_words(words)
        d = self.aligner
        self.last_fit = None
        try:
            d.set_align_text(" ".join(words))
            d.start_utt()
            d.process_raw(pcm.tobytes(), full_utt=True)
            d.end_utt()
            if d.hyp() is None:
                return None
            total = self._score(d)
            speech = sum(sg.end_frame - sg.start_frame + 1 for sg in d.seg()
                         if normalise_phone(sg.word) != "sil")
            self.last_fit = (total - self._loop_score(pcm)) / max(speech, 1)
            if self.last_fit < -MISFIT:
                return None
            d.set_alignment()
            d.start_utt()
            d.process_raw(pcm.tobytes(), full_utt=True)
            d.end_utt()
            segs = _alignment_phones(d.get_alignment())
        except RuntimeError:
            return None
        if not segs:
            return None
        return _cover(segs, n, offset)


    def _score(self, d) -> float:
        """Acoustic log score of a decoder's last utterance (logmath units)."""
        lm = d.get_logmath()
        return float(sum(lm.log(max(sg.ascore, 1e-300)) for sg in d.seg()))

    def _loop_score(self, pcm) -> float:
        """Acoustic score of the free phone loop: what the audio best fits. The loop without
        the bilabial bias, as ``MISFIT`` was measured with, whichever loop recognises (on 107
        real clips with their transcripts the biased loop moved the fit by -0.9 per frame
        (median), at most 2.8, and no decision: the check should not follow that tuning)."""
        if self._plain is None:
            self._plain = self._phone_loop(0.0, **SETTINGS["allphone"])
        d = self._plain
        d.start_utt()
        d.process_raw(pcm.tobytes(), full_utt=True)
        d.end_utt()
        return self._score(d)


_LM_DIR = None
_LM_FILES = {}


def _boosted_lm_file(source: str, boost: float) -> str:
    """The boosted phone LM as a file (pocketsphinx reads models from files), written once per
    process into a temporary folder that is removed at exit; every file's fresh decoder
    (``Recogniser.reset``) then only reads it (~25 ms)."""
    global _LM_DIR
    key = (source, float(boost))
    if key not in _LM_FILES or not os.path.exists(_LM_FILES[key]):
        # (again when the file has gone: a temporary-folder cleaner, or a forked copy of this
        # process that removed the folder at its exit)
        import tempfile
        if _LM_DIR is None or not os.path.isdir(_LM_DIR.name):
            _LM_DIR = tempfile.TemporaryDirectory(prefix="fapkit-lm-")
        path = os.path.join(_LM_DIR.name, f"phone-{len(_LM_FILES)}.arpa")
        boosted_phone_lm(source, path, boost)
        _LM_FILES[key] = path
    return _LM_FILES[key]


def boosted_phone_lm(source: str, path: str, boost: float, phones=BILABIALS) -> None:
    """Write the phone LM ``source`` (any format pocketsphinx reads) to ``path`` as ARPA text with
    every n-gram whose history (the words before the last) holds one of ``phones`` made
    ``boost`` (log10) likelier (``BILABIAL_BOOST``). Back-off weights are kept: the model is no
    longer normalised, which the decoder does not need (the phone loop only compares paths;
    ~10 ms, 0.4 MB)."""
    from pocketsphinx import Config, LogMath, NGramModel
    plain = path + ".plain"
    # the model reads through the LogMath and Config it was made with: keep both alive until
    # it is written (a temporary LogMath is freed early and the file gets garbage numbers)
    config, logmath = Config(), LogMath()
    NGramModel(config, logmath, source).write(plain, NGramModel.str_to_type("arpa"))
    targets = set(phones)
    order = 0
    with open(plain, encoding="ascii") as f, open(path, "w", encoding="ascii") as out:
        for line in f:
            if line.startswith("\\") and line.rstrip().endswith("-grams:"):
                order = int(line[1])
            elif order and "\t" in line:
                # "log10 p<TAB>w1<TAB>...<TAB>wN[<TAB>back-off]", as pocketsphinx writes it
                fields = line.rstrip("\n").split("\t")
                p = float(fields[0])
                if not -100.0 <= p <= 0.0:
                    raise FapkitError(f"{source}: pocketsphinx wrote the phone LM with a "
                                      f"probability of 10^{p:g}; expected log10 in [-99, 0]")
                if len(fields) > order and targets.intersection(fields[1:order]):
                    fields[0] = f"{p + boost:.4f}"
                    line = "\t".join(fields) + "\n"
            out.write(line)
    os.remove(plain)


def _alignment_phones(alignment) -> list:
    if alignment is None:
        return []
    return [(ph.start / FRAME_RATE, (ph.start + ph.duration) / FRAME_RATE, normalise_phone(ph.name))
            for w in alignment for ph in w]


def _cover(segs, n_s: float, offset: float) -> list:
    """Segments sorted, clipped to [0, n_s], gaps filled with ``sil``, shifted by ``offset``."""
    out, t = [], 0.0
    for a, b, p in sorted(segs):
        a, b = max(a, t), min(b, n_s)
        if b <= a:
            continue
        if a > t + 1e-9:
            out.append((t, a, "sil"))
        out.append((a, b, p))
        t = b
    if t < n_s - 1e-9:
        out.append((t, n_s, "sil"))
    return [(a + offset, b + offset, p) for a, b, p in merge(out)]


def transcript_words(text: str) -> list:
    """Words of a transcript for the aligner: lower case, letters a-z and apostrophes (accents
    stripped, numbers and punctuation dropped), as the CMU dictionary spells its entries."""
    from .lts import letters
    out = []
    for token in re.split(r"[^\w']+|_", text.replace("\u2019", "'")):
        word = "'".join(letters(part) for part in token.split("'")).strip("'")
        if word:
            out.append(word)
    return out
