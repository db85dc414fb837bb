"""The fuzz gate (issue 12): a short fixed-seed run of ``tools/fuzz.py`` through ``fapkit.read``,
each input under a time and a memory-growth limit; and the gate's own limits catch what they
are for. ``python tools/fuzz.py --long SECONDS`` runs for longer."""
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "fuzz.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("fapkit_fuzz_tool", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_short_fixed_seed_run_has_no_failure(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(TOOL.parents[1]))
    proc = subprocess.run([sys.executable, str(TOOL), "--inputs", "400", "--seed", "0",
                           "--time-limit", "10", "--mem-limit", "500", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "400 inputs" in proc.stdout and "failures: 0" in proc.stdout, proc.stdout
    assert "slowest per byte" in proc.stdout and "most memory per byte" in proc.stdout
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def fuzz():
    return load_tool()


@pytest.fixture(scope="module")
def seeds(fuzz):
    return dict(fuzz.seeds())


def test_seeds_cover_the_hostile_shapes(fuzz, seeds):
    names = set(seeds)
    assert {f"fap_quant{q}.fba" for q in range(32)} <= names
    assert {"skip_run.fba", "empty_planes.fba", "trailing.fba"} <= names
    corpus = Path(fuzz.CORPUS)
    if corpus.is_dir():
        assert {p.name for p in corpus.glob("*.fap")} <= names
        assert {p.name for p in corpus.glob("*.fdp")} <= names


def test_the_time_limit_stops_an_input_and_fails_the_run(tmp_path, fuzz, seeds):
    big = seeds["empty_planes.fba"]
    lines = []
    summary = fuzz.run([("empty_planes.fba", big)], time_limit=0.05, mem_limit_mb=500,
                       out_dir=str(tmp_path), log=lines.append)
    assert summary["outcomes"] == {"TIMEOUT": 1}
    assert summary["inputs"] == 1 and len(summary["failures"]) == 1
    assert (tmp_path / "fuzz-fail-1.bin").read_bytes() == big


def test_the_memory_limit_catches_growth(tmp_path, fuzz, seeds):
    big = seeds["empty_planes.fba"]   # about 80 MB of arrays
    summary = fuzz.run([("empty_planes.fba", big)], time_limit=60, mem_limit_mb=10,
                       out_dir=str(tmp_path), log=lambda *a: None)
    assert summary["outcomes"] in ({"OVER LIMIT": 1}, {"MEMORY": 1})
    assert len(summary["failures"]) == 1


@pytest.mark.parametrize("bad", [b"", b"\x00\x00\x01\xba", b"not a stream at all"])
def test_check_names_a_fapkit_outcome(bad, fuzz):
    assert isinstance(fuzz.check(bad), str)
