"""``--method`` / ``--text`` / ``--text-file`` of ``fapkit speech2fap`` and ``speech_to_fap(method=,
text=)`` (the phonetic estimator behind the file loop)."""
import warnings
from pathlib import Path

import numpy as np
import pytest

import fapkit
from fapkit.cli.main import main
from fapkit.errors import AudioWarning, FapkitError
from fapkit.speech import phonetic, speech_to_fap
from fapkit.speech.estimator import resolve_method
from fapkit.speech.files import speech_file_to_sequence

pytest.importorskip("pocketsphinx")

FRONT = Path("/usr/share/sounds/alsa/Front_Center.wav")


def _need_alsa():
    if not FRONT.exists():
        pytest.skip(f"{FRONT} absent (Debian alsa-utils)")


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        return fn(*a, **kw)


def test_method_names():
    assert resolve_method("auto") == "phonetic"
    assert resolve_method("auto", weights="paper") == "network"
    assert resolve_method("network") == "network"
    with pytest.raises(FapkitError, match="expected one of auto, phonetic, network"):
        resolve_method("magic")


def test_cli_phonetic_with_text_matches_the_api(tmp_path, capsys):
    _need_alsa()
    out = tmp_path / "fc.fap"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        assert main(["speech2fap", str(FRONT), "-o", str(out), "--text", "front center",
                     "--method", "phonetic"]) == 0
        api = speech_to_fap(FRONT, text="front center")
    seq = fapkit.read(out)
    api.name = seq.name
    assert seq == api
    assert seq.faps_used() == sorted([1, *phonetic.OUTPUT_FAPS])
    assert "FAPs 1, 3, 4, 5" in capsys.readouterr().out


def test_cli_text_file(tmp_path, capsys):
    _need_alsa()
    txt = tmp_path / "talk.txt"
    txt.write_text("Front center.\n", encoding="utf-8")
    out = tmp_path / "fc.fap"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AudioWarning)
        assert main(["speech2fap", str(FRONT), "-o", str(out), "--text-file", str(txt)]) == 0
        direct = speech_file_to_sequence(FRONT, text="front center")
    assert np.array_equal(fapkit.read(out).values, direct.values)


def test_cli_bad_text_file_is_one_line(tmp_path, capsys):
    _need_alsa()
    txt = tmp_path / "talk.txt"
    txt.write_bytes(b"caf\xe9")
    assert main(["speech2fap", str(FRONT), "-o", str(tmp_path / "o.fap"), "--text-file",
                 str(txt)]) == 2
    err = capsys.readouterr().err.strip()
    assert "talk.txt: not UTF-8 text (byte 0xe9 at offset 3)" in err and "\n" not in err
    assert not (tmp_path / "o.fap").exists()


def test_cli_empty_transcript_is_one_line(tmp_path, capsys):
    _need_alsa()
    assert main(["speech2fap", str(FRONT), "-o", str(tmp_path / "o.fap"), "--text", " "]) == 2
    err = capsys.readouterr().err.strip()
    assert "transcript is empty" in err and "\n" not in err


def test_text_needs_the_phonetic_method(tmp_path, capsys):
    _need_alsa()
    assert main(["speech2fap", str(FRONT), "-o", str(tmp_path / "o.fap"), "--text", "front",
                 "--method", "network"]) == 2
    assert "needs method 'phonetic'" in capsys.readouterr().err
    with pytest.raises(FapkitError, match="text= needs method='phonetic'"):
        speech_to_fap(np.zeros(16000), 16000, method="network", text="hello")
    with pytest.raises(FapkitError, match="only apply to method='network'"):
        speech_to_fap(np.zeros(16000), 16000, method="phonetic", pause_tau=0.1)


def test_network_method_is_still_the_streaming_network():
    x = np.random.default_rng(0).standard_normal(16000).astype(np.float32) * 0.1
    a = speech_to_fap(x, 16000, method="network")
    b = speech_to_fap(x, 16000, weights="context")         # auto + weights -> network
    assert a.faps_used() == [1, 3, 6, 7, 12, 13]
    assert np.array_equal(a.values, b.values)


def test_file_and_array_give_the_same_frames_at_48k():
    _need_alsa()
    import soundfile as sf
    x, rate = sf.read(FRONT, dtype="float32")
    a = _quiet(speech_file_to_sequence, FRONT)               # streamed, resampled in the stream
    b = _quiet(speech_to_fap, x, rate)
    assert np.array_equal(a.values, b.values) and np.array_equal(a.viseme, b.viseme)
