"""fapkit.rates: one table of the frame rates each part accepts (issue 12 item 5)."""
import warnings

import numpy as np
import pytest

import fapkit
from fapkit.cli.main import main
from fapkit.errors import ArgumentError, DecodeError, EncodeError, FormatWarning
from fapkit.rates import FRAME_RATES, check_frame_rate, rate_text, register_rate_range

HUGE = "1" * 400


def header_fap(tmp_path, fps_text):
    seq = fapkit.FapSequence.from_tracks({"open_jaw": [100, 200, 300]}, fps=25, name="r")
    path = tmp_path / "r.fap"
    fapkit.write(seq, path)
    lines = path.read_bytes().split(b"\n")
    lines[0] = b"2.1 r " + fps_text.encode() + b" 3"
    path.write_bytes(b"\n".join(lines))
    return path


def test_the_table_holds_every_part_and_a_new_one_can_join():
    assert {"reader", "render", "speech"} <= set(FRAME_RATES)
    for r in FRAME_RATES.values():
        assert 0 < r.low < r.high < float("inf")
        assert r.low in r and r.high in r and r.low / 2 not in r and "nan" not in r
    extra = register_rate_range("test-part", 1, 2, "a test")
    try:
        with pytest.raises(ArgumentError, match=r"^x: frame rate 3 fps is outside the range of "
                                                r"a test \(1 to 2 fps\)$"):
            check_frame_rate("test-part", 3, source="x")
        assert check_frame_rate("test-part", "1.5") == 1.5 and extra.part == "test-part"
    finally:
        del FRAME_RATES["test-part"]


@pytest.mark.parametrize("fps, match", [
    (HUGE, r"frame rate 111111111111\.\.\.\(400 characters\) is not a finite number$"),
    (10 ** 400, r"\(401 characters\) is not a finite number$"),
    ("nan", "is not a number"), (0, "is not positive"), (-25, "is not positive"),
    (1e6, r"1e\+06 fps is outside the range of rendering \(0.01 to 1000 fps\)"),
])
def test_one_line_and_no_number_echoed_whole(fps, match):
    with pytest.raises(ArgumentError, match=match) as e:
        check_frame_rate("render", fps)
    assert len(str(e.value)) < 120


def test_rate_text_shortens_only_long_numbers():
    assert rate_text("29.97") == "29.97" and rate_text(25.0) == "25"
    assert rate_text(HUGE) == "111111111111...(400 characters)"


def test_reader_a_400_digit_rate_is_not_finite_and_not_echoed(tmp_path):
    with pytest.raises(DecodeError, match=r"r.fap, line 1: the header's frame rate "
                                          r"111111111111\.\.\.\(400 characters\) is not a finite"):
        fapkit.read(header_fap(tmp_path, HUGE))
    with pytest.raises(DecodeError, match="frame rate 0 is not positive"):
        fapkit.read(header_fap(tmp_path, "0"))


@pytest.mark.parametrize("fps_text", ["1e308", "1e-308", "5e-324", "2147483648", "1000000"])
def test_reader_warns_outside_the_plausible_range_and_reads(tmp_path, fps_text):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = fapkit.read(header_fap(tmp_path, fps_text))
    found = [str(w.message) for w in caught if "outside the range" in str(w.message)]
    assert len(found) == 1 and "line 1: the header's frame rate" in found[0]
    assert found[0].endswith("fps is outside the range of plausible FAP streams (0.1 to 1000 fps); "
                             "read as given")
    assert all(len(str(w.message)) < 250 for w in caught)
    assert seq.fps == float(fps_text) and len(seq) == 3


@pytest.mark.parametrize("fps_text", ["1e308", "1e-308", "5e-324", "2147483648", "1000000"])
def test_render_refuses_a_stream_rate_outside_its_range(tmp_path, capsys, fps_text):
    path = header_fap(tmp_path, fps_text)
    with warnings.catch_warnings(record=True) as caught:   # (main resets the filters)
        assert main(["render", str(path), "-o", str(tmp_path / "o.gif"), "--quiet"]) == 2
    assert all(issubclass(w.category, FormatWarning) for w in caught)
    err = capsys.readouterr().err
    assert err.count("fapkit: error:") == 1 and "outside the range of rendering" in err
    assert "choose one with --fps" in err and not (tmp_path / "o.gif").exists()


def test_render_library_refuses_rates_outside_its_range():
    from fapkit.render.sequence import output_frame_count
    from fapkit.render.writers import GifWriter
    seq = fapkit.FapSequence.from_tracks({"open_jaw": [1, 2]}, fps=1e-308)
    with pytest.raises(ArgumentError, match="outside the range of rendering"):
        output_frame_count(seq)
    with pytest.raises(ArgumentError, match="last too long to render"):
        output_frame_count(seq, 25)
    with pytest.raises(EncodeError, match="outside the range of rendering"):
        GifWriter("x.gif", 1e308)


@pytest.mark.parametrize("fps", ["1e6", "1e7", "1e9", "20000", "0.1", HUGE])
def test_speech_cli_refuses_rates_outside_its_range(tmp_path, capsys, fps):
    with pytest.raises(SystemExit) as e:
        main(["speech2fap", str(tmp_path / "x.wav"), "-o", str(tmp_path / "x.fap"), "--fps", fps])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected a" in err and "1..200" in err and HUGE not in err


@pytest.mark.parametrize("fps", [1e6, 1e7, 1e9, 20000, 0.1])
def test_speech_library_refuses_rates_outside_its_range(fps):
    from fapkit.speech.estimator import speech_to_fap
    with pytest.raises(ArgumentError, match=r"outside the range of the speech estimator \(1 to "
                                            r"200 fps\)"):
        speech_to_fap(np.zeros(16000, np.float32), 16000, fps=fps)
