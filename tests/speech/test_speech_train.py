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
