#!/usr/bin/env python3
"""Compare phone recognisers for the phonetic estimator on real speech (issue 10, items 1-2).

For each directory of ``<name>.wav`` + ``<name>.lab`` (HTK phone labels from a forced alignment
of the transcript: tools/align_real_speech.py, or the corpora under /work/corpus) and each
variant (``allphone``, ``words``, ``text`` = the transcript path with the corpus' text, plus
decoder settings as ``allphone:beam=1e-10,pbeam=1e-10``), runs fapkit.speech.phonetic on every
clip and prints per set:

* phone accuracy: share of 10 ms frames whose recognised phone equals the reference phone
  (``ph``), and whose viseme does (``vis``);
* ``r``: Pearson r of open_jaw against the reference trajectory (the same coarticulation from
  the reference phones, corpus.targets_for), clips concatenated;
* ``r/clip``: the same, per clip, mean over the clips (tools/eval_speech.py's headline);
* ``pause``: frames inside reference pauses of >= 150 ms with open_jaw < 5 % of the clip's peak;
  ``open``: frames inside reference phones with open_jaw >= 5 % of the peak;
* ``pbm``: /p b m/ closed at the phone centre: the inner-lip gap (FP 2.2 - 2.3) of the generic
  head deformed with the frame's FAPs within 20 % of neutral -> the clip's 95th percentile gap;
* ``xRT``: audio seconds per CPU second of estimation (one decoder set reused, start-up excluded;
  see tools/bench_speech.py for the whole-method figure with start-up).

    python tools/compare_phonetic.py /work/corpus/eval_drascula --variants allphone words text
    python tools/compare_phonetic.py DIR --variants allphone allphone:beam=1e-10,pbeam=1e-10 --max-clips 40
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from fapkit import spec
from fapkit.speech import corpus, phones, phonetic, visemes

JAW = spec.fap("open_jaw").index


def parse_variant(v: str) -> tuple:
    name, _, opts = v.partition(":")
    kw = {}
    for item in filter(None, opts.split(",")):
        k, _, val = item.partition("=")
        if val in ("True", "False"):
            kw[k] = val == "True"
            continue
        kw[k] = float(val) if any(c in val for c in ".e") or val.isdigit() else val
        if isinstance(kw[k], float) and kw[k].is_integer() and "e" not in val and "." not in val:
            kw[k] = int(kw[k])
    return name, kw


def clips(d: Path, max_clips: int) -> list:
    texts = {}
    idx = d / "corpus.json"
    if idx.exists():
        texts = {e["id"]: e.get("text") for e in json.loads(idx.read_text())}
    out = []
    for wav in sorted(d.glob("*.wav")):
        lab = wav.with_suffix(".lab")
        if lab.exists():
            out.append((wav.stem, wav, corpus.read_htk_lab(lab), texts.get(wav.stem)))
    if max_clips and len(out) > max_clips:
        step = len(out) / max_clips
        out = [out[int(i * step)] for i in range(max_clips)]
    return out


def frame_labels(segs, n10: int) -> list:
    lab = ["sil"] * n10
    for a, b, p in segs:
        p = phones.normalise_phone(p) if p != "pau" else "sil"
        for k in range(int(round(a * 100)), min(n10, int(round(b * 100)))):
            lab[k] = p
    return lab


def viseme_of(p: str) -> str:
    v = visemes.PHONE_VISEMES.get(p, "sil")
    return v[0] if isinstance(v, tuple) else v


_GAP = None


def gaps(values: np.ndarray) -> np.ndarray:
    """Inner-lip gap FP 2.2 - 2.3 (model units) of the generic head per frame, float64 (n,):
    the head's linear basis (exact for the lip FAPs, first order for the jaw rotation; within
    1 % of the full deformation on real clips) with its lip contact (crossed lips = 0)."""
    global _GAP
    if _GAP is None:
        from fapkit.face import generic_head
        h = generic_head()
        ids = [h.fp_vertex["2.2"], h.fp_vertex["2.3"]]
        B = h.linear_basis(ids)
        _GAP = (h.vertices[ids[0]] - h.vertices[ids[1]], B[0] - B[1])
    d0, D = _GAP
    d = d0[None, :] + np.asarray(values, np.float64) @ D.T
    return np.where(d[:, 1] > 0, np.linalg.norm(d, axis=1), 0.0)


def score_clip(x16, ref_segs, seq, segs) -> dict:
    tg = corpus.targets_for(ref_segs, len(x16), seq.fps)
    n = min(len(tg["fap"]), len(seq.values))
    est = seq.values[:n, JAW].astype(np.float64)
    ref = tg["fap"][:n, 0].astype(np.float64)
    t = tg["times"][:n]
    # frames inside reference pauses >= 150 ms
    inside = np.zeros(n, bool)
    for a, b, p in ref_segs:
        if p in ("pau", "sil") and b - a >= 0.15:
            inside |= (t >= a) & (t < b)
    peak = est.max() if est.max() > 0 else 1.0
    quiet = est < 0.05 * peak
    speech = np.zeros(n, bool)
    for a, b, p in ref_segs:
        if p not in ("pau", "sil"):
            speech |= (t >= a) & (t < b)
    # phones at 10 ms
    n10 = len(x16) // 160
    rl, el = frame_labels(ref_segs, n10), frame_labels(segs, n10)
    ph_ok = sum(a == b for a, b in zip(rl, el))
    vis_ok = sum(viseme_of(a) == viseme_of(b) for a, b in zip(rl, el))
    # /p b m/ closure
    centres = [0.5 * (a + b) for a, b, p in ref_segs if p in ("p", "b", "m", "em")]
    rows = sorted({min(n - 1, int(np.argmin(np.abs(t - c)))) for c in centres})
    closed = 0
    if rows:
        g = gaps(seq.values[:n])
        p95 = np.percentile(g, 95)
        closed = int(np.sum(g[rows] <= 0.2 * p95)) if p95 > 0 else len(rows)
    return {"est": est, "ref": ref, "pause_n": int(inside.sum()), "pause_ok": int((quiet & inside).sum()),
            "speech_n": int(speech.sum()), "speech_ok": int((~quiet & speech).sum()),
            "r_clip": float(np.corrcoef(est, ref)[0, 1]) if est.std() > 0 and ref.std() > 0 else np.nan,
            "n10": n10, "ph_ok": ph_ok, "vis_ok": vis_ok, "pbm_n": len(rows), "pbm_ok": closed}


def run(d: Path, variant: str, max_clips: int, closure: bool) -> dict:
    name, kw = parse_variant(variant)
    method = "allphone" if name == "text" else name
    rec = phones.Recogniser(method, **kw)
    rec.recogniser                  # start-up outside the timing
    tot = {"est": [], "ref": [], "r_clip": [], "pause_n": 0, "pause_ok": 0, "speech_n": 0,
           "speech_ok": 0, "n10": 0, "ph_ok": 0, "vis_ok": 0, "pbm_n": 0, "pbm_ok": 0}
    seconds, spent, warned = 0.0, 0.0, 0
    for stem, wav, ref_segs, text in clips(d, max_clips):
        x16 = corpus.load_wav16(wav)
        if name == "text" and not text:
            continue
        t0 = time.process_time()
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            est = phonetic.PhoneticToFap(30.0, text=text if name == "text" else None, recogniser=rec,
                                         total_s=len(x16) / 16000)
            est.collect = []
            parts = [est.feed_arrays(x16), est.flush_arrays()]
        spent += time.process_time() - t0
        warned += sum(issubclass(k.category, phonetic.AlignmentWarning) for k in w)
        seconds += len(x16) / 16000
        from fapkit.stream import FapSequence
        nums = np.concatenate([p[0] for p in parts])
        vals = np.concatenate([p[1] for p in parts])
        seq = FapSequence(30.0, nums, np.tile(est.mask, (len(nums), 1)), vals,
                          np.concatenate([p[2] for p in parts]))
        if not closure:
            seq.values[:, [spec.fap(k).index for k in visemes.LIP_FAPS]] = 0
        s = score_clip(x16, ref_segs, seq, est.collect)
        for k in tot:
            if isinstance(tot[k], list):
                tot[k].append(s[k])
            else:
                tot[k] += s[k]
    est, ref = np.concatenate(tot["est"]), np.concatenate(tot["ref"])
    return {"variant": variant, "clips": len(tot["est"]), "minutes": seconds / 60,
            "ph": tot["ph_ok"] / max(1, tot["n10"]), "vis": tot["vis_ok"] / max(1, tot["n10"]),
            "r": float(np.corrcoef(est, ref)[0, 1]), "r_clip": float(np.nanmean(tot["r_clip"])),
            "open": tot["speech_ok"] / max(1, tot["speech_n"]),
            "pause": tot["pause_ok"] / max(1, tot["pause_n"]), "pause_n": tot["pause_n"],
            "pbm": tot["pbm_ok"] / max(1, tot["pbm_n"]), "pbm_n": tot["pbm_n"],
            "xrt": seconds / max(spent, 1e-9), "warnings": warned}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--variants", nargs="+", default=["allphone", "words", "text"])
    ap.add_argument("--max-clips", type=int, default=0, help="at most this many clips per set (0: all)")
    ap.add_argument("--gate", help="energy gate FLOOR_DB,MIN_PAUSE_S (phonetic.GATE_FLOOR_DB, "
                    "GATE_MIN_PAUSE_S; 0,1e9 turns it off)")
    ap.add_argument("--no-lips", action="store_true",
                    help="score /p b m/ on the five mouth FAPs only (lip FAPs zeroed)")
    args = ap.parse_args(argv)
    if args.gate:
        phonetic.GATE_FLOOR_DB, phonetic.GATE_MIN_PAUSE_S = (float(v) for v in args.gate.split(","))
    print(f"{'set':<22} {'variant':<34} {'clips':>5} {'min':>5} {'ph':>5} {'vis':>5} {'r':>5} "
          f"{'r/clip':>6} {'pause':>11} {'open':>5} {'pbm':>11} {'xRT':>6} {'warn':>4}")
    for d in args.dirs:
        for v in args.variants:
            m = run(d, v, args.max_clips, not args.no_lips)
            print(f"{d.name:<22} {v:<34} {m['clips']:>5} {m['minutes']:>5.1f} {m['ph']:>5.2f} "
                  f"{m['vis']:>5.2f} {m['r']:>5.2f} {m['r_clip']:>6.2f} {m['pause']:>5.0%} ({m['pause_n']:>4}) "
                  f"{m['open']:>5.0%} "
                  f"{m['pbm']:>5.0%} ({m['pbm_n']:>3}) {m['xrt']:>6.1f} {m['warnings']:>4}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
