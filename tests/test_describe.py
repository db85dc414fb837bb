"""fapkit.describe: the summary ``fapkit info`` prints, as a library function."""
import json
import warnings
from pathlib import Path

import fapkit
from fapkit.cli.main import main
from fapkit.describe import describe_file, read_noting_warnings, summarise

DATA = Path(__file__).resolve().parent / "data" / "fap_text"


def test_text_stream_summary_is_what_info_prints_as_json(capsys):
    path = str(DATA / "canonical.fap")
    info = describe_file(path)
    assert main(["info", path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(info))
    assert info["format"] == "fap" and info["frames"] == 3 and "bitstream" not in info
    jaw = next(e for e in info["faps"] if e["name"] == "open_jaw")
    assert (jaw["fap"], jaw["unit"], jaw["min"], jaw["max"], jaw["frames"]) == (3, "MNS", -8, 240, 3)
    viseme = next(e for e in info["faps"] if e["fap"] == 1)
    assert viseme["selected"] == [0, 3, 10] and "min" not in viseme


def test_bitstream_summary_describes_the_planes_from_one_read_or_a_second(tmp_path):
    fba = tmp_path / "c.fba"
    seq = fapkit.read(DATA / "canonical.fap")
    fapkit.write(seq, fba)
    info = describe_file(str(fba))
    assert info["format"] == "fba" and info["bitstream"]["i_planes"] >= 1
    again = summarise(fapkit.read(fba), "fba", [], str(fba))  # no description given: re-read
    assert again["bitstream"] == info["bitstream"]
    with open(fba, "rb") as f:       # a file object: no name, the same description
        assert describe_file(f)["bitstream"] == info["bitstream"]


def test_reading_warnings_are_collected_not_shown():
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # a warning that escaped would fail here
        seq, fmt, messages, facts = read_noting_warnings(DATA / "comments_blank.fap")
    assert fmt.name == "fap" and facts is None and len(seq)
    assert messages and all(isinstance(m, str) for m in messages)
