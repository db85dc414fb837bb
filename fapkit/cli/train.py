"""``fapkit train``: train the speech-to-FAP network on a corpus (needs the ``train`` extra)."""
from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train the speech-to-FAP network (torch; extra 'train')",
        description="Train the 20-15-5 speech-to-FAP network by backpropagation on a corpus "
                    "made by tools/make_speech_corpus.py (audio + phone-derived FAP targets) "
                    "or on a folder of recordings (labelled by forced alignment of NAME.txt "
                    "where it exists, by the phonetic estimator's phone recognition where not); "
                    "split 'train' trains, split 'val' picks the best epoch ('test' for a corpus "
                    "without 'val', with a note). Seeded and reproducible. Needs torch: "
                    "pip install 'fapkit[train]'.")
    p.add_argument("corpus", help="corpus directory (with corpus.json), or a folder of your own "
                                  "recordings (optionally with NAME.txt transcripts), labelled "
                                  "first by the phonetic estimator")
    p.add_argument("--labels", metavar="DIR", default=None,
                   help="where the labels of a folder of recordings go (default: "
                        "FOLDER/fapkit-labels; reused when the recordings did not change)")
    p.add_argument("-o", "--output", required=True, help="weights file to write (.npz)")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--context", default="0,0", metavar="PAST,FUTURE",
                   help="blocks of context (default 0,0 = the paper's 11 inputs; FUTURE <= 1 "
                        "keeps the 2-frame latency)")
    p.add_argument("--inputs", choices=("lpc", "reflection"), default="lpc",
                   help="LPC predictor (paper) or reflection coefficients")
    p.add_argument("--hidden", default="20,15", help="hidden layer sizes (paper: 20,15)")
    p.add_argument("--viseme-hidden", default="24",
                   help="hidden layer sizes of the viseme classifier head (FAP 1); '' for none")
    p.add_argument("--speed-perturb", default="0.9,1.1",
                   help="speed-perturbation factors for extra training copies; '' for none")
    p.add_argument("--targets", choices=("phones", "video"), default="phones",
                   help="phone-derived targets (default) or the paper's route: FAPs estimated "
                        "from a marker video of them (make_speech_corpus.py --video-targets)")
    p.add_argument("--silence-weight", type=float, default=1.0, metavar="W",
                   help="loss weight of frames labelled silence and of the frame on either "
                        "side of a pause (default 1 = plain MSE)")
    p.add_argument("--silence-clean-db", type=float, default=None, metavar="DB",
                   help="training only: a frame labelled silence whose energy is within DB "
                        "of the running speech peak gets weight 0 (default: keep all labels)")
    p.add_argument("--channel-augment", action="store_true",
                   help="pass the gain/noise copy through a random recording channel too "
                        "(spectral tilt, high-pass, low-pass)")
    p.add_argument("--real-augment", type=int, default=0, metavar="N",
                   help="N extra copies of each training utterance, each through a random real "
                        "recording condition (room reverberation, background noise or hum, "
                        "level -40..0 dBFS, MP3/Opus round trip)")
    p.add_argument("--bilabial-closure", type=float, default=0.0, metavar="S",
                   help="store in the weights: at run time open_jaw is scaled by 1 - S x the "
                        "viseme head's probability of /p b m/ (default 0 = off)")
    p.add_argument("--pause-tau", type=float, default=None, metavar="S",
                   help="store in the weights: the decay time constant in pauses at run time, "
                        "seconds (default: the estimator's)")
    p.add_argument("--init", default=None, metavar="WEIGHTS",
                   help="start from these weights (default, paper, context or a .npz) instead "
                        "of at random: fine-tuning (same --context, --inputs, --hidden)")
    p.add_argument("--no-augment", action="store_true",
                   help="no gain/noise, channel or speed augmentation")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import FapkitError
    from ..speech.train import train

    try:
        past, future = (int(v) for v in args.context.split(","))
        hidden = tuple(int(v) for v in args.hidden.split(","))
        vis_hidden = tuple(int(v) for v in args.viseme_hidden.split(",") if v.strip())
        speed = tuple(float(v) for v in args.speed_perturb.split(",") if v.strip())
    except ValueError:
        raise FapkitError(f"--context wants PAST,FUTURE and --hidden N,M integers, got "
                          f"{args.context!r} / {args.hidden!r}") from None
    if future > 1:
        raise FapkitError("--context FUTURE above 1 would exceed the 2-frame latency budget")
    net = train(args.corpus, past=past, future=future, hidden=hidden, epochs=args.epochs,
                seed=args.seed, lr=args.lr, batch=args.batch, augment_data=not args.no_augment,
                input_kind=args.inputs, viseme_hidden=vis_hidden, speed_perturb=speed,
                targets=args.targets, silence_weight=args.silence_weight,
                silence_clean_db=args.silence_clean_db, channel_augment=args.channel_augment,
                real_augment=args.real_augment, bilabial_closure=args.bilabial_closure,
                pause_tau=args.pause_tau, init=args.init,
                labels_dir=args.labels)
    net.save(args.output)
    print(f"{args.output}: {net.n_inputs}-{'-'.join(str(h) for h in hidden)}-5 network, "
          f"validation MSE {net.meta['val_mse_halved']:.5f} (halved units)")
    return 0
