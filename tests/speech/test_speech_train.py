"""Loss weights of ``fapkit train`` (fapkit/speech/train.py ``frame_weights``, ``--silence-weight``,
``--silence-clean-db``)."""
import numpy as np
import pytest

from fapkit.cli.main import main
from fapkit.speech.network import load_network
from fapkit.speech.train import frame_weights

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
