#!/usr/bin/env python
"""Train the lip-closure detector (fapkit/speech/bilabial.py) on forced-aligned real speech.

Frames of 10 ms are labelled from each clip's phones (``NAME.segs``, the layout of
tools/make_real_corpus.py): /p b m/, pause (``pau``/``sil`` and after the last phone), or other
speech. Every training clip is used clean and through ``--copies`` random real recording
conditions (``fapkit.speech.train.recording_condition`` after a random microphone channel:
rooms, background noise, level, MP3/Opus), and during training the spectra get a random tilt
and a masked band. The network (torch, CPU) is the module's: 4 dilated convolutions of 5 taps,
``--hidden`` channels, ``--lookahead`` frames of future; cross-entropy with /p b m/ weighted 3.
The epoch kept is the one whose area under the ROC curve (/p b m/ frames against other speech
frames) is best on average over the ``--val`` sets. The weights, the prior of the running
spectral mean (the clean training speech's mean shape) and the provenance go to ``-o``
(default: the shipped file).

    python tools/train_bilabial.py /work/corpus/real_train:train --val /work/corpus/real_train:val \\
        --val /work/corpus/dev_val_reverb --val /work/corpus/dev_val_opus --val /work/corpus/dev_val_level-40

About 5 minutes on 2 cores (2,200 training clips of 25 minutes with the copies). The network
method's streaming detector (``weights/bilabial_stream.npz``, estimator.py) is the same command
with ``--hop 320 --hidden 16 --lookahead 2 --float32 -o fapkit/speech/weights/bilabial_stream.npz``
(about 3 minutes).
"""
from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from fapkit.speech import bilabial, corpus, train  # noqa: E402

PAUSES = ("sil", "pau", "h#")


def frame_classes(phones, n: int, hop: int = bilabial.HOP) -> np.ndarray:
    """Class per detector frame (0 other speech, 1 /p b m/, 2 pause) from (start, end, phone)."""
    t = (np.arange(n) * hop + bilabial.WIN / 2) / 16000.0
    y = np.full(n, 2, np.int64)
    for a, b, p in phones:
        k = (t >= a) & (t < b)
        y[k] = 1 if p in ("p", "b", "m") else 2 if p in PAUSES else 0
    return y


def raw_features(x: np.ndarray, hop: int = bilabial.HOP) -> np.ndarray:
    """The detector's log-mel frames of a clip (float64, as the shipped 10 ms detector)."""
    return bilabial.log_mel(bilabial.frames(np.asarray(x, np.float64), hop))


def load_set(spec_: str, copies: int = 0, rng=None, rooms=None, log=print,
             hop: int = bilabial.HOP) -> list:
    """[(raw log-mel (n, 41), classes (n,))] of a set, each clip clean and ``copies`` times
    through a recording condition."""
    import eval_speech as E
    path, split = E.parse_set(spec_)
    out = []
    entries = [e for e in corpus.read_index(path) if E._keep(e, split)]
    t0 = time.time()
    for i, e in enumerate(entries):
        x = corpus.load_wav16(Path(path) / f"{e['id']}.wav")
        phones = corpus.read_festival_segs(Path(path) / f"{e['id']}.segs")
        versions = [x] + [train.recording_condition(train.random_channel(x, rng), rng, rooms=rooms)
                          for _ in range(copies)]
        for v in versions:
            r = raw_features(v, hop)
            out.append((r, frame_classes(phones, len(r), hop)))
        if copies and (i + 1) % 100 == 0:
            log(f"  {spec_}: {i + 1}/{len(entries)} clips ({time.time() - t0:.0f} s)")
    return out


def speech_prior(clips) -> np.ndarray:
    """Mean spectral shape (log mel minus log power) of the louder 40 % of frames."""
    r = np.concatenate([c[0] for c in clips])
    loud = r[:, -1] > np.percentile(r[:, -1], 60)
    return (r[loud, :-1] - r[loud, -1:]).mean(axis=0)


def normalise(clips, prior) -> list:
    return [(bilabial.Normaliser(prior)(r).astype(np.float32), y) for r, y in clips]


def make_net(torch, n_in, hidden, dilations, lookahead, dropout):
    reach = 4 * sum(dilations)

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            layers, c = [], n_in
            for d in dilations:
                layers += [torch.nn.Conv1d(c, hidden, 5, dilation=d), torch.nn.ReLU(),
                           torch.nn.Dropout(dropout)]
                c = hidden
            layers.append(torch.nn.Conv1d(hidden, 3, 1))
            self.f = torch.nn.Sequential(*layers)

        def forward(self, x):     # (B, C, T) -> (B, 3, T); output t sees t - reach + L .. t + L
            return self.f(torch.nn.functional.pad(x, (reach - lookahead, lookahead)))

    return Net()


def auc(torch, net, clips) -> float:
    """Area under the ROC curve of P(/p b m/): /p b m/ frames against other speech frames."""
    ps, ys = [], []
    with torch.no_grad():
        for x, y in clips:
            ps.append(torch.softmax(net(torch.tensor(x).T[None]), 1)[0, bilabial.BILABIAL].numpy())
            ys.append(y)
    p, y = np.concatenate(ps), np.concatenate(ys)
    s, pos = p[y != 2], y[y != 2] == 1
    order = np.argsort(-s, kind="stable")
    tp, fp = np.cumsum(pos[order]), np.cumsum(~pos[order])
    trapezoid = getattr(np, "trapezoid", None) or np.trapz     # numpy < 2 has only trapz
    return float(trapezoid(tp / tp[-1], fp / fp[-1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("train_set", help="labelled real corpus (DIR or DIR:SPLIT)")
    ap.add_argument("--val", action="append", required=True, help="set(s) that choose the epoch")
    ap.add_argument("-o", "--output", type=Path, default=bilabial.WEIGHTS)
    ap.add_argument("--copies", type=int, default=4, help="recording-condition copies per clip")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lookahead", type=int, default=6, help="frames of look-ahead")
    ap.add_argument("--hop", type=int, default=bilabial.HOP,
                    help="16 kHz samples per frame (default 160: 10 ms)")
    ap.add_argument("--dropout", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--float32", action="store_true",
                    help="store the weights as float32 (the detector then computes in float32)")
    args = ap.parse_args(argv)
    try:
        import torch
    except ImportError:
        print("train_bilabial: needs torch (pip install 'fapkit[train]')", file=sys.stderr)
        return 2
    warnings.simplefilter("ignore")
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed + 1)
    rooms = [train.room_impulse_response(rng) for _ in range(24)]
    print(f"features of {args.train_set} (+{args.copies} condition copies per clip)", flush=True)
    tr_raw = load_set(args.train_set, args.copies, rng, rooms, hop=args.hop)
    prior = speech_prior(tr_raw[::args.copies + 1])            # the clean copies
    tr = normalise(tr_raw, prior)
    vals = {v: normalise(load_set(v, hop=args.hop), prior) for v in args.val}
    dilations = (1, 2, 4, 8)
    net = make_net(torch, tr[0][0].shape[1], args.hidden, dilations, args.lookahead, args.dropout)
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-5)
    weight = torch.tensor([1.0, 3.0, 1.0])
    n_mel = bilabial.NMEL
    best, best_state, best_epoch = -1.0, None, -1
    for epoch in range(args.epochs):
        net.train()
        t0, total, nb = time.time(), 0.0, 0
        order = rng.permutation(len(tr))
        for k in range(0, len(order), 32):
            xs, ys = [], []
            for i in order[k:k + 32]:
                x, y = tr[i]
                if len(x) > 300:
                    s = rng.integers(0, len(x) - 300)
                    x, y = x[s:s + 300], y[s:s + 300]
                xs.append(np.pad(x, ((0, 300 - len(x)), (0, 0))))
                ys.append(np.pad(y, (0, 300 - len(y)), constant_values=-1))
            xb = np.stack(xs)
            # a random spectral tilt and one masked band (a few mel bands) per window
            xb[:, :, :n_mel] += (rng.normal(0, 0.5, (len(xb), 1, 1))
                                 * np.linspace(-1, 1, n_mel)).astype(np.float32)
            for r in range(len(xb)):
                f0, w = rng.integers(0, n_mel - 4), rng.integers(0, 5)
                xb[r, :, f0:f0 + w] = 0.0
            loss = torch.nn.functional.cross_entropy(net(torch.tensor(xb).transpose(1, 2)),
                                                     torch.tensor(np.stack(ys)), weight=weight,
                                                     ignore_index=-1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, nb = total + loss.item(), nb + 1
        net.eval()
        scores = {v: auc(torch, net, c) for v, c in vals.items()}
        mean = float(np.mean(list(scores.values())))
        print(f"epoch {epoch}: loss {total / nb:.3f}, val AUC " +
              ", ".join(f"{Path(v).name} {s:.3f}" for v, s in scores.items()) +
              f", mean {mean:.3f} ({time.time() - t0:.0f} s)", flush=True)
        if mean > best:
            best, best_epoch = mean, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    net.load_state_dict(best_state)
    convs = [m for m in net.f if isinstance(m, torch.nn.Conv1d)]
    dtype = np.float32 if args.float32 else np.float64
    arrays = {f"w{i}": c.weight.detach().numpy().astype(dtype) for i, c in enumerate(convs)}
    arrays.update({f"b{i}": c.bias.detach().numpy().astype(dtype) for i, c in enumerate(convs)})
    command = "python tools/train_bilabial.py " + " ".join(sys.argv[1:] if argv is None else argv)
    meta = {"made": datetime.date.today().isoformat(), "command": command,
            "train_set": args.train_set, "copies": args.copies, "epoch": best_epoch,
            "val_auc": round(best, 4), "torch": torch.__version__, "seed": args.seed,
            "hop": args.hop, "hidden": args.hidden}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_name(args.output.name + ".tmp.npz")
    np.savez(tmp, prior=prior, dilations=np.array(dilations), lookahead=np.array(args.lookahead),
             hop=np.array(args.hop),
             meta=np.array(json.dumps(meta)), **arrays)
    tmp.replace(args.output)
    print(f"wrote {args.output}: epoch {best_epoch}, mean val AUC {best:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
