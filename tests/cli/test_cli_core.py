"""The core subcommands: info, validate, convert, plot; one-line errors; --help everywhere."""
import json

import numpy as np
import pytest

import fapkit
from fapkit.cli.main import SUBCOMMANDS, build_parser, main


@pytest.fixture
def talk(tmp_path):
    t = np.arange(50)
    seq = fapkit.FapSequence.from_tracks(
        {"open_jaw": 400 + 300 * np.sin(t / 4), "stretch_l_cornerlip": 60 * np.cos(t / 6)},
        fps=25, name="talk")
    path = tmp_path / "talk.fap"
    fapkit.write(seq, path)
    return path, seq


def test_help_for_every_subcommand(capsys):
    parser = build_parser()
    names = set(parser._subparsers._group_actions[0].choices)
    assert {"info", "validate", "convert", "plot"} <= names <= set(SUBCOMMANDS)
    for name in sorted(names):
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert f"usage: fapkit {name}" in capsys.readouterr().out


def test_info_text_and_json(talk, capsys):
    path, seq = talk
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "fap, 50 frames at 25 fps, 2.000 s" in out
    assert "open_jaw" in out and "stretch_l_cornerlip" in out
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 50 and info["fps"] == 25 and info["format"] == "fap"
    jaw = [f for f in info["faps"] if f["fap"] == 3][0]
    assert (jaw["min"], jaw["max"]) == (int(seq.values[:, 2].min()), int(seq.values[:, 2].max()))


def test_validate_exit_codes(talk, tmp_path, capsys):
    path, _ = talk
    assert main(["validate", str(path)]) == 0
    assert "0 error(s)" in capsys.readouterr().out
    bad = fapkit.FapSequence.from_tracks({"open_jaw": [0, 9000]}, fps=25)
    bad_path = tmp_path / "bad.fap"
    fapkit.write(bad, bad_path)
    assert main(["validate", str(bad_path), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["errors"] == 1 and report["findings"][0]["fap_name"] == "open_jaw"
    missing = tmp_path / "missing.fap"
    assert main(["validate", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fapkit: error:") and "missing.fap" in err and err.count("\n") == 1


def test_unreadable_file_is_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.fap"
    junk.write_bytes(b"\x7fELF\x00\x00 not a fap file")
    assert main(["info", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fapkit: error:") and "junk.fap" in err and "Traceback" not in err


def test_convert_text_round_trip(talk, tmp_path, capsys):
    path, seq = talk
    out = tmp_path / "copy.fap"
    assert main(["convert", str(path), str(out)]) == 0
    assert fapkit.read(out) == seq
    assert out.read_bytes() == path.read_bytes()
    assert main(["convert", str(path), str(tmp_path / "x.fap"), "--fap-quant", "4"]) == 2
    assert "applies to .fba output only" in capsys.readouterr().err


def test_plot_writes_png(talk, tmp_path, capsys):
    path, _ = talk
    out = tmp_path / "tracks.png"
    assert main(["plot", str(path), str(path), "--fap", "open_jaw", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "1 FAPs: 3" in capsys.readouterr().out
    assert main(["plot", str(path), "--fap", "no_such_fap", "-o", str(out)]) == 2
    assert "no FAP named 'no_such_fap'" in capsys.readouterr().err
