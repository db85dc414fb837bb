"""Loss weights of ``fapkit train`` (fapkit/speech/train.py ``frame_weights``, ``--silence-weight``,
``--silence-clean-db``) and the split that selects the epoch (``selection_entries``)."""
import json

import numpy as np
import pytest

from fapkit.cli.main import main
from fapkit.errors import FapkitError
from fapkit.speech.network import load_network
from fapkit.speech.train import frame_weights, selection_entries, train

from test_speech_cli import _tiny_corpus

# frames:           0    1     2     3     4    5    6     7
SILENT = np.array([1,   1,    0,    0,    1,   1,   0,    0], bool)
REL_DB = np.array([-60, -40,  -3,   -2,   -8,  -50, -1,   -4], float)


def test_frame_weights_default_is_all_ones():
    w = frame_weights(SILENT, REL_DB)
    assert w.dtype == np.float32
    assert w.tolist() == [1.0] * 8


def test_silence_weight_covers_silence_and_the_frames_next_to_pauses():
    # silence 0-1 and 4-5; neighbours 2, 3 and 6 (7 is two frames from a pause)
    assert frame_weights(SILENT, REL_DB, 4.0).tolist() == [4, 4, 4, 4, 4, 4, 4, 1]


def test_clean_drops_silence_labels_with_speech_energy():
    # frame 4 is labelled silence at -8 dB re the peak: speech the alignment missed ->
    # weight 0, and it no longer makes frame 3 a pause neighbour; frame 5 (-50 dB) stays
    # silence and keeps frame 6 a neighbour.
    assert frame_weights(SILENT, REL_DB, 4.0, 20.0).tolist() == [4, 4, 4, 1, 0, 4, 4, 1]
    assert frame_weights(SILENT, REL_DB, 1.0, 20.0).tolist() == [1, 1, 1, 1, 0, 1, 1, 1]
    # a stricter margin keeps the label
    assert frame_weights(SILENT, REL_DB, 1.0, 5.0).tolist() == [1] * 8


def test_train_cli_silence_weight_one_is_the_default_bit_for_bit(tmp_path):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c")
    nets = {}
    for name, extra in (("plain", []), ("one", ["--silence-weight", "1"]),
                        ("four", ["--silence-weight", "4"])):
        out = tmp_path / f"{name}.npz"
        assert main(["train", str(tmp_path / "c"), "-o", str(out), "--epochs", "2",
                     "--seed", "3", "--viseme-hidden", "", *extra]) == 0
        nets[name] = load_network(out)
    assert all(np.array_equal(a, b) for a, b in zip(nets["plain"].weights, nets["one"].weights))
    assert not all(np.array_equal(a, b) for a, b in zip(nets["plain"].weights,
                                                        nets["four"].weights))
    assert nets["four"].meta["silence_weight"] == 4.0


# --- epoch selection on the "val" split (train.selection_entries) -----------------------------

def _entries(*splits):
    return [{"id": f"u{i}", "split": s} for i, s in enumerate(splits)]


def test_selection_uses_val_and_never_test():
    notes = []
    name, va = selection_entries(_entries("train", "test", "val", "train", "val",
                                          "heldout_voice"), notes.append)
    assert name == "val" and [e["id"] for e in va] == ["u2", "u4"]
    assert notes == []


def test_selection_falls_back_to_test_with_a_note_for_old_corpora():
    notes = []
    name, va = selection_entries(_entries("train", "test", "heldout_voice", "test"), notes.append)
    assert name == "test" and [e["id"] for e in va] == ["u1", "u3"]
    assert len(notes) == 1 and "no 'val' split" in notes[0] and "'test'" in notes[0]


def _relabel(d, splits):
    entries = json.loads((d / "corpus.json").read_text())
    for e, s in zip(entries, splits):
        e["split"] = s
    (d / "corpus.json").write_text(json.dumps(entries))


def test_train_cli_selects_on_val_and_records_it(tmp_path, capsys):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c", n=3)
    _relabel(tmp_path / "c", ["train", "test", "val"])
    out = tmp_path / "w.npz"
    assert main(["train", str(tmp_path / "c"), "-o", str(out), "--epochs", "1", "--seed", "0",
                 "--viseme-hidden", "", "--speed-perturb", "", "--no-augment"]) == 0
    log = capsys.readouterr().out
    assert "split 'val', 1 utterances" in log and "no 'val' split" not in log
    net = load_network(out)
    assert net.meta["selection_split"] == "val"


def test_train_cli_old_corpus_selects_on_test_with_a_note(tmp_path, capsys):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c")                    # train + test, no val
    out = tmp_path / "w.npz"
    assert main(["train", str(tmp_path / "c"), "-o", str(out), "--epochs", "1", "--seed", "0",
                 "--viseme-hidden", "", "--speed-perturb", "", "--no-augment"]) == 0
    log = capsys.readouterr().out
    assert "no 'val' split" in log and "split 'test', 1 utterances" in log
    assert load_network(out).meta["selection_split"] == "test"


def test_train_without_val_or_test_is_an_error(tmp_path):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c")
    _relabel(tmp_path / "c", ["train", "heldout_voice"])
    with pytest.raises(FapkitError, match="no 'val' or 'test' utterances"):
        train(tmp_path / "c", epochs=1, viseme_hidden=(), speed_perturb=(), augment_data=False,
              log=lambda m: None)


# ---------------------------------------------------------------- channel augmentation
def _tone_mix(n=16000):
    t = np.arange(n) / 16000
    return (0.3 * np.sin(2 * np.pi * 100 * t) + 0.3 * np.sin(2 * np.pi * 6000 * t)).astype(np.float32)


def test_random_channel_keeps_the_level_and_is_seeded():
    from fapkit.speech.train import random_channel
    x = _tone_mix()
    y = random_channel(x, np.random.default_rng(3))
    assert np.isfinite(y).all()
    assert np.sqrt(np.mean(y ** 2)) == pytest.approx(np.sqrt(np.mean(x.astype(float) ** 2)), rel=1e-9)
    assert np.array_equal(y, random_channel(x, np.random.default_rng(3)))


def test_random_channel_changes_the_spectrum():
    # Over many draws the filters must move the balance between 100 Hz and 6 kHz both ways
    # (tilt up and down, high-pass, low-pass): a channel that did nothing would keep it at 1.
    from fapkit.speech.train import random_channel
    x = _tone_mix()
    ratios = []
    for seed in range(40):
        y = random_channel(x, np.random.default_rng(seed))
        spec = np.abs(np.fft.rfft(y))          # 1 Hz bins over one second
        ratios.append(spec[6000] / spec[100])
    ratios = np.array(ratios)
    assert ratios.min() < 0.7 and ratios.max() > 1.3


def test_augment_without_channel_draws_what_it_always_drew():
    # channel=False must not consume random numbers, so weights trained without
    # --channel-augment stay bit-identical to those made before the option existed.
    from fapkit.speech.train import augment
    x = _tone_mix(4000)
    a = augment(x, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    gain = 10 ** (rng.uniform(-20, 0) / 20)
    level = np.sqrt(np.mean(x.astype(np.float64) ** 2) + 1e-12)
    snr_db = rng.uniform(25, 45)
    noise = rng.standard_normal(len(x)) * level * 10 ** (-snr_db / 20)
    assert np.array_equal(a, (gain * (x + noise)).astype(np.float32))
    assert not np.array_equal(augment(x, np.random.default_rng(7), channel=True), a)


def test_train_cli_channel_augment_is_recorded(tmp_path):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c")
    out = tmp_path / "w.npz"
    assert main(["train", str(tmp_path / "c"), "-o", str(out), "--epochs", "1", "--hidden", "4,3",
                 "--viseme-hidden", "", "--speed-perturb", "", "--channel-augment"]) == 0
    assert load_network(out).meta["channel_augment"] is True


# ---------------------------------------------------------------- real recording conditions
def test_recording_condition_is_seeded_and_keeps_length_and_range():
    from fapkit.speech.train import recording_condition

    x = _tone_bursts()
    a = recording_condition(x, np.random.default_rng(0))
    b = recording_condition(x, np.random.default_rng(0))
    assert a.dtype == np.float32 and len(a) == len(x)
    assert np.array_equal(a, b)
    assert np.max(np.abs(a)) <= 1.0
    # a steady background fills the pauses (the digital silence of the clean clip is gone)
    assert np.mean(np.abs(a[:4000])) > 0


def _tone_bursts():
    t = np.arange(32000) / 16000
    x = 0.3 * np.sin(2 * np.pi * 220 * t) * ((t > 0.5) & (t < 1.5))
    return x.astype(np.float32)


def test_room_response_starts_with_the_direct_sound():
    from fapkit.speech.train import room_impulse_response

    for seed in range(3):
        h = room_impulse_response(np.random.default_rng(seed))
        assert np.argmax(np.abs(h)) == 0 and np.abs(h[0]) == 1.0
        assert len(h) > 1600                 # a tail of 0.1 s or more (RT60 >= 0.2 s)


@pytest.mark.parametrize("codec,bitrate", [("mp3", 32000), ("opus", 16000)])
def test_codec_round_trip_is_aligned(codec, bitrate):
    pytest.importorskip("av")
    from fapkit.speech.train import codec_round_trip

    x = _tone_bursts().astype(np.float64)
    y = codec_round_trip(x, codec, bitrate)
    assert len(y) == len(x)
    # the burst is where it was (the encoder delay removed) and still close to the input
    assert np.corrcoef(x, y)[0, 1] > 0.9


def test_speed_perturbation_without_phone_timings_resamples_the_targets(tmp_path):
    from fapkit.speech import corpus
    from fapkit.speech.train import speed_perturbed

    x = _tone_bursts()
    n = corpus.n_blocks(len(x), 30.0)
    fap = np.zeros((n, 5), np.float32)
    fap[15:45, 0] = 0.5                          # open while the tone sounds (0.5-1.5 s)
    tg = {"fap": fap, "viseme": np.where(fap[:, 0] > 0, 10, 0).astype(np.int8),
          "silent": fap[:, 0] == 0, "times": corpus.targets_for([], len(x))["times"]}
    y, tgy = speed_perturbed(tmp_path, {"id": "none"}, x, 0.8, 30.0, tg)
    assert len(tgy["fap"]) == corpus.n_blocks(len(y), 30.0)
    # played 1.25 x as long: the open stretch now runs 0.625-1.875 s
    t = tgy["times"]
    assert np.all(tgy["fap"][(t > 0.7) & (t < 1.8), 0] > 0.4)
    assert np.all(tgy["silent"][(t < 0.55) | (t > 1.95)])


# ---------------------------------------------------------------- a folder of recordings
def _folder(d, n=3, with_text=(0,)):
    import soundfile as sf

    d.mkdir()
    for i in range(n):
        sf.write(d / f"rec{i}.wav", _tone_bursts() * (0.5 + 0.2 * i), 16000)
        if i in with_text:
            (d / f"rec{i}.txt").write_text("a short transcript\n", encoding="utf-8")


def _fake_teacher(calls):
    """A labeller with the phonetic estimator's signature: open while the tone sounds."""
    from fapkit.stream import FapSequence

    def label(x, rate, *, fps=30.0, text=None):
        calls.append(text)
        from fapkit.speech import corpus
        n = corpus.n_blocks(len(x), fps)
        env = np.array([np.abs(x[int(i * rate / fps):int((i + 1) * rate / fps)]).max()
                        for i in range(n)])
        jaw = np.where(env > 0.01, 300, 0)
        vis = np.zeros((n, 4), np.int64)
        vis[:, 0] = np.where(jaw > 0, 10, 0)
        vis[:, 2] = 63
        return FapSequence.from_tracks({"open_jaw": jaw}, fps, viseme=vis)
    return label


def test_label_folder_makes_a_corpus_with_alignment_where_a_transcript_exists(tmp_path):
    from fapkit.speech import corpus

    _folder(tmp_path / "rec")
    calls = []
    out = corpus.label_folder(tmp_path / "rec", tmp_path / "lab", labeller=_fake_teacher(calls),
                              log=lambda s: None)
    entries = corpus.read_index(out)
    assert [e["labels"] for e in entries] == ["alignment", "recognition", "recognition"]
    assert calls == ["a short transcript", None, None]
    assert [e["split"] for e in entries] == ["train", "train", "val"]
    x, tg = corpus.load_utterance(out, entries[0])
    t = tg["times"]
    assert np.all(tg["silent"][t < 0.45]) and not tg["silent"][(t > 0.6) & (t < 1.4)].any()
    assert np.isclose(tg["fap"][30, 0], 300 / corpus_scale())
    # the same files again: reused, not labelled again
    corpus.label_folder(tmp_path / "rec", tmp_path / "lab", labeller=_fake_teacher(calls),
                        log=lambda s: None)
    assert len(calls) == 3


def corpus_scale():
    from fapkit import spec
    from fapkit.stream import normalization_scale
    return normalization_scale()[spec.fap("open_jaw").index]


def test_label_folder_errors(tmp_path):
    from fapkit.speech import corpus

    (tmp_path / "one").mkdir()
    _folder(tmp_path / "few", n=1)
    with pytest.raises(FapkitError, match="at least 2"):
        corpus.label_folder(tmp_path / "few", tmp_path / "lab", labeller=_fake_teacher([]))
    _folder(tmp_path / "bad", n=2, with_text=())
    (tmp_path / "bad" / "rec1.txt").write_bytes(b"caf\xe9\n")
    with pytest.raises(FapkitError, match="not UTF-8"):
        corpus.label_folder(tmp_path / "bad", tmp_path / "lab2", labeller=_fake_teacher([]),
                            log=lambda s: None)


def test_train_cli_on_a_folder_of_recordings(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    from fapkit.speech import corpus

    _folder(tmp_path / "rec", n=3)
    monkeypatch.setattr(corpus, "_teacher", lambda: _fake_teacher([]))
    out = tmp_path / "w.npz"
    assert main(["train", str(tmp_path / "rec"), "-o", str(out), "--epochs", "1",
                 "--hidden", "4,3", "--viseme-hidden", "4", "--real-augment", "1",
                 "--bilabial-closure", "0.5", "--labels", str(tmp_path / "lab")]) == 0
    net = load_network(out)
    assert net.meta["real_augment"] == 1 and net.meta["bilabial_closure"] == 0.5
    assert (tmp_path / "lab" / "corpus.json").exists()


def test_train_init_starts_from_given_weights_and_checks_the_shape(tmp_path):
    pytest.importorskip("torch")
    _tiny_corpus(tmp_path / "c")
    with pytest.raises(FapkitError, match="start weights have context"):
        train(tmp_path / "c", hidden=(4, 3), epochs=1, viseme_hidden=(), speed_perturb=(),
              init="paper", log=lambda s: None)
    net = train(tmp_path / "c", epochs=1, viseme_hidden=(), speed_perturb=(), init="paper",
                lr=1e-9, log=lambda s: None)
    paper = load_network("paper")
    # a vanishing learning rate leaves the start weights (float32 round trip) and statistics
    assert np.allclose(net.weights[0], paper.weights[0], atol=1e-6)
    assert np.array_equal(net.mean, paper.mean) and net.meta["init"] == "paper"
