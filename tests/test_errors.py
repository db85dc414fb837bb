"""The exception tree: bad arguments are ``ValueError``s too; library messages name no CLI option
(the command adds its own hint)."""
import ast
import re
from pathlib import Path

import numpy as np
import pytest

from fapkit import FapSequence
from fapkit.errors import ArgumentError, DecodeError, FapkitError, UnknownFormatError
from fapkit.io import registry

PKG = Path(__file__).resolve().parents[1] / "fapkit"


def test_a_wrong_shaped_mask_is_a_value_error():
    with pytest.raises(ValueError, match=r"mask must have shape \(2, 68\), got \(2, 3\)") as info:
        FapSequence(25.0, np.arange(2), np.zeros((2, 3), bool), np.zeros((2, 68), np.int32))
    assert isinstance(info.value, ArgumentError) and isinstance(info.value, FapkitError)


@pytest.mark.parametrize("call, message", [
    (lambda: __import__("fapkit.render.renderer", fromlist=["Renderer"]).Renderer(0, 10),
     "image size must be positive"),
    (lambda: __import__("fapkit.audio", fromlist=["check_rate"]).check_rate(0.5),
     "sample rate must be a positive whole number"),
    (lambda: __import__("fapkit.video.estimate", fromlist=["parse_faps"]).parse_faps("1"),
     "is high-level"),
    (lambda: FapSequence.concatenate([]), "nothing to concatenate"),
])
def test_bad_arguments_are_value_errors(call, message):
    with pytest.raises(ValueError, match=message) as info:
        call()
    assert isinstance(info.value, ArgumentError)


def test_an_unknown_render_output_is_an_unknown_format():
    from fapkit.render.writers import output_kind
    with pytest.raises(UnknownFormatError, match="cannot tell the output from the extension"):
        output_kind("out.xyz")


def test_a_frame_folder_without_frames_is_bad_input(tmp_path):
    from fapkit.video.io import open_frames
    with pytest.raises(DecodeError, match="a frame folder must hold PNG files"):
        open_frames(tmp_path)


def test_a_face_file_read_as_a_stream_says_its_kind_and_the_cli_adds_the_options(tmp_path):
    from fapkit.cli.main import error_message
    path = tmp_path / "alice.fdp"
    path.write_text('<?xml version="1.0"?>\n<xfdp>\n</xfdp>\n')
    with pytest.raises(UnknownFormatError, match="not a FAP stream; it is used as the face") as info:
        registry.read(path)
    assert info.value.file_kind == "face" and "--" not in str(info.value)
    assert error_message(info.value).endswith("; give it to validate --face or render --face-points")
    wav = tmp_path / "x.wav"
    wav.write_bytes(b"RIFF\0\0\0\0WAVEfmt ")
    with pytest.raises(UnknownFormatError) as info:
        registry.read(wav)
    assert info.value.file_kind is None and error_message(info.value) == str(info.value)


#: The command line may name its own options; the library may not.
_NOT_CHECKED = ("cli",)


def _raised_strings(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and node.exc is not None:
            for sub in ast.walk(node.exc):
                if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                    yield node.lineno, sub.value


def test_library_messages_name_no_cli_option():
    bad = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        if rel.startswith(_NOT_CHECKED):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for lineno, text in _raised_strings(tree):
            if re.search(r"(^|[\s(/'\"])--[a-z]", text):
                bad.append(f"{rel}:{lineno}: {text}")
        for node in ast.walk(tree):   # the registry's not-a-stream descriptions too
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "register_not_a_stream":
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Constant) and isinstance(sub.value, str) and "--" in sub.value:
                        bad.append(f"{rel}:{node.lineno}: {sub.value}")
    assert bad == []


def test_speech_argument_errors_are_value_errors():
    # issue 11: bad arguments of the speech producer are ArgumentError, so `except ValueError` works
    import numpy as np

    from fapkit.speech.estimator import speech_to_fap
    from fapkit.speech.vad import SpeechDetector
    x = np.zeros(16000, np.float32)
    with pytest.raises(ValueError, match="method 'guess'"):
        speech_to_fap(x, 16000, method="guess")
    with pytest.raises(ValueError, match="pass rate="):
        speech_to_fap(x)
    with pytest.raises(ValueError, match=r"audio must be \(n,\) or \(n, channels\)"):
        speech_to_fap(np.zeros((10, 2, 2), np.float32), 16000, method="network")
    with pytest.raises(ValueError, match="lookahead must be 0 or 1"):
        SpeechDetector(30.0, lookahead=3)
