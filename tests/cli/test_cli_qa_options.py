"""QA of options: nonsense values are refused before any work, in one line that names the
option and the command whose --help explains it."""
import pytest

import fapkit
from fapkit.cli.main import main
from fapkit.errors import EncodeError
from fapkit.io import fba


def usage_error(argv, capsys):
    """Run argv, expect argparse to refuse it; return the single stderr line."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("fapkit: error: ") and err.count("\n") == 1 and "usage:" not in err
    return err


@pytest.mark.parametrize("opts, match", [
    (["--bitrate", "500", "--fap-quant", "3"], "argument --fap-quant: not allowed with argument --bitrate"),
    (["--bitrate", "nan"], "argument --bitrate: expected a finite number > 0, got 'nan'"),
    (["--bitrate", "inf"], "argument --bitrate: expected a finite number > 0, got 'inf'"),
    (["--bitrate", "0"], "argument --bitrate: expected a number > 0, got '0'"),
    (["--fap-quant", "32"], "argument --fap-quant: expected an integer 0..31, got '32'"),
    (["--fap-quant", "1.5"], "argument --fap-quant: expected an integer 0..31, got '1.5'"),
    (["--i-interval", "0"], "argument --i-interval: expected an integer > 0, got '0'"),
])
def test_convert_options(tmp_path, talk, capsys, opts, match):
    out = tmp_path / "x.fba"
    err = usage_error(["convert", str(talk), str(out), *opts], capsys)
    assert match in err and "(see 'fapkit convert --help')" in err
    assert not out.exists()


def test_fba_api_refuses_nan_bitrate(talk):
    seq = fapkit.read(talk)
    for bad in (float("nan"), float("inf"), 0, -3, "100"):
        with pytest.raises(EncodeError, match="bitrate must be a positive, finite number"):
            fba.encode_fba(seq, bitrate=bad)


def test_convert_help_names_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["convert", "--help"])
    out = " ".join(capsys.readouterr().out.split())   # help is wrapped to the terminal width
    assert "default 1" in out and "OUT.fba" in out and "only where needed" in out


@pytest.mark.parametrize("opts, match", [
    (["--size", "99999x99999"], "argument --size: at most 8192 pixels a side"),
    (["--size", "0x0"], "width and height must be positive"),
    (["--size", "12x"], "expected WIDTHxHEIGHT such as 352x288"),
    (["--fps", "0"], "argument --fps: expected a number 0.01..1000, got '0'"),
    (["--fps", "inf"], "argument --fps: expected a finite number 0.01..1000, got 'inf'"),
    (["--fps", "1e6"], "argument --fps: expected a number 0.01..1000, got '1e6'"),
    (["--view", "nonsense"], "argument --view: invalid choice: 'nonsense'"),
    (["--supersample", "0"], "argument --supersample: expected an integer > 0"),
])
def test_render_options(tmp_path, talk, capsys, opts, match):
    err = usage_error(["render", str(talk), "-o", str(tmp_path / "x.gif"), *opts], capsys)
    assert match in err and "(see 'fapkit render --help')" in err


def test_render_size_times_supersample_is_bounded(tmp_path, talk, capsys):
    out = tmp_path / "x.gif"
    assert main(["render", str(talk), "-o", str(out), "--size", "5000x5000", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == ("fapkit: error: --size 5000x5000 with --supersample 2 draws 10000x10000 pixels; "
                   "at most 8192 a side (lower --size or --supersample)\n")
    assert not out.exists()


@pytest.mark.parametrize("opts, match", [
    (["--window", "-5"], "argument --window: expected an integer > 0, got '-5'"),
    (["--min-pixels", "0"], "argument --min-pixels: expected an integer > 0, got '0'"),
    (["--t1", "5"], "argument --t1: expected a number 0..1, got '5'"),
    (["--t2", "800"], "argument --t2: expected a number 0..765, got '800'"),
    (["--fps", "nan"], "argument --fps: expected a finite number > 0, got 'nan'"),
    (["--tolerance", "0"], "argument --tolerance: expected a number > 0, got '0'"),
])
def test_video2fap_options(tmp_path, capsys, opts, match):
    err = usage_error(["video2fap", "v.mp4", "-o", str(tmp_path / "x.fap"), *opts], capsys)
    assert match in err and "(see 'fapkit video2fap --help')" in err


def test_unknown_command_and_missing_argument_are_one_line(capsys):
    assert "argument COMMAND: invalid choice: 'nonsense'" in usage_error(["nonsense"], capsys)
    err = usage_error(["info"], capsys)
    assert "the following arguments are required: FILE (see 'fapkit info --help')" in err


def test_help_still_shows_usage(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["render", "--help"])
    assert exc.value.code == 0 and "usage: fapkit render" in capsys.readouterr().out


def test_render_transparent_gif_says_it_is_white(tmp_path, talk):
    out = tmp_path / "x.gif"
    with pytest.warns(fapkit.errors.FapkitWarning, match="--transparent applies to PNG frames; the GIF gets a white"):
        assert main(["render", str(talk), "-o", str(out), "--transparent", "--size", "16x16",
                     "--supersample", "1", "--quiet"]) == 0
    assert out.read_bytes()[:6] == b"GIF89a"


def test_face_info_feature_points_without_a_file(tmp_path, capsys):
    pytest.importorskip("fapkit.face")
    assert main(["face", "info", "--feature-points", str(tmp_path / "x.fpt")]) == 2
    assert capsys.readouterr().err == \
        "fapkit: error: --feature-points goes with FILE (the generic head has its own)\n"
