#!/usr/bin/env python
"""Fit ``auto``'s open_jaw combination (fapkit/speech/autojaw.py) on a labelled real corpus.

For every clip of the set (the layout of tools/make_real_corpus.py; ``DIR:SPLIT`` keeps one
split): the phonetic estimator's frames (phone recognition with the pause gate and the noise
subtraction, as ``auto`` runs it, without the network), the network's frames (the default
weights as ``auto`` runs them: ``estimator.blend_network``), and the reference open_jaw of the
forced alignment (``corpus.targets_for``). The weights are the ridge least-squares fit of the
reference on ``autojaw.features`` over the frames where the phonetic jaw is open (the closed
ones keep it at run time), written with their provenance to ``-o`` (default: the shipped
file). Then it prints open_jaw r (mean over clips) of the fixed blend and of the fit on the
``--check`` sets.

    python tools/fit_auto_jaw.py /work/corpus/real_train:train --check /work/corpus/dev_val
"""
from __future__ import annotations

import argparse
import datetime
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from fapkit import spec  # noqa: E402
from fapkit.speech import autojaw, phones, phonetic  # noqa: E402
from fapkit.speech.estimator import blend_network  # noqa: E402

JAW = spec.fap("open_jaw").index


def clip_frames(clip, rec) -> tuple:
    """(features (n, k), phonetic jaw (n,), reference jaw (n,)) of one labelled clip."""
    import eval_speech as E
    segs = phonetic.phone_segments(clip["x"], 16000, recogniser=rec)
    vals, fap1 = phonetic.fap_frames(segs, clip["times"], True)
    net = blend_network(float(E.FPS))
    a, b = net.feed_arrays(clip["x"]), net.flush_arrays()
    n = clip["n"]
    nv = E.fit_to(np.concatenate([a[1], b[1]]).astype(np.float64), n)
    nvis = E.fit_to(np.concatenate([a[2], b[2]])[:, 0], n)
    cols = [spec.fap(k).index for k in phonetic.OUTPUT_FAPS]
    X = autojaw.features(vals[:, cols].astype(np.float64), fap1[:, 0], nv, nvis)
    ref = clip["tg"]["fap"][:, 0] * E.SCALE[0]
    return X, vals[:, JAW].astype(np.float64), ref


def load(spec_text: str, rec) -> list:
    import eval_speech as E
    path, split = E.parse_set(spec_text)
    clips = [c for c in E.load_real_set(Path(path), split) if "tg" in c]
    if not clips:
        raise SystemExit(f"fit_auto_jaw: {spec_text}: no labelled clips")
    out = []
    for i, c in enumerate(clips):
        out.append(clip_frames(c, rec))
        if (i + 1) % 50 == 0:
            print(f"  {spec_text}: {i + 1}/{len(clips)} clips", file=sys.stderr)
    return out


def mean_r(rows, w) -> float:
    rs = []
    for X, pj, ref in rows:
        if w is None:
            # the fixed blend this replaces: 0.4 network + 0.6 phonetic where open
            nj = X[:, len(phonetic.OUTPUT_FAPS)] * autojaw.SCALE
            jaw = np.where(autojaw.closed(pj), pj, 0.6 * pj + 0.4 * nj)
        else:
            jaw = autojaw.combine(pj, X, w)
        if jaw.std() > 0 and ref.std() > 0 and len(ref) >= 10:
            rs.append(float(np.corrcoef(jaw, ref)[0, 1]))
    return float(np.mean(rs)) if rs else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("train", help="labelled real set (DIR or DIR:SPLIT)")
    ap.add_argument("-o", "--output", type=Path,
                    default=ROOT / "fapkit" / "speech" / "weights" / autojaw.FILE)
    ap.add_argument("--check", action="append", default=[], metavar="SET",
                    help="sets to report open_jaw r on (repeatable)")
    ap.add_argument("--ridge", type=float, default=autojaw.RIDGE)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rec = phones.Recogniser(phonetic.METHOD)
    rows = load(args.train, rec)
    X = np.vstack([r[0] for r in rows])
    pj = np.concatenate([r[1] for r in rows])
    ref = np.concatenate([r[2] for r in rows])
    use = ~autojaw.closed(pj)
    w = autojaw.fit(X[use], ref[use], args.ridge)
    meta = {"train": args.train, "clips": len(rows), "frames": int(use.sum()), "ridge": args.ridge,
            "made": datetime.date.today().isoformat(),
            "command": "python tools/fit_auto_jaw.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    autojaw.save(args.output, w, meta)
    print(f"wrote {args.output}: {len(w)} weights from {use.sum()} open frames of {len(rows)} clips")
    print(f"| set | open_jaw r: fixed blend | fitted |\n|---|---|---|\n"
          f"| {args.train} (fit) | {mean_r(rows, None):.4f} | {mean_r(rows, w):.4f} |")
    for s in args.check:
        chk = load(s, rec)
        print(f"| {s} | {mean_r(chk, None):.4f} | {mean_r(chk, w):.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
