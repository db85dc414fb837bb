"""Fixtures shared by the CLI tests."""
import numpy as np
import pytest

import fapkit


@pytest.fixture
def talk(tmp_path):
    """A small canonical .fap file (20 frames of open_jaw) in a temporary folder."""
    t = np.arange(20)
    seq = fapkit.FapSequence.from_tracks({"open_jaw": 400 + 300 * np.sin(t / 4)}, fps=25, name="talk")
    path = tmp_path / "talk.fap"
    fapkit.write(seq, path)
    return path


@pytest.fixture
def one_error_line(capsys):
    """Read stderr and check it is exactly one fapkit error line, naming no temporary file."""
    def check():
        err = capsys.readouterr().err
        assert err.startswith("fapkit: error: ") and err.count("\n") == 1 and "Traceback" not in err
        assert ".tmp" not in err and "[Errno" not in err
        return err
    return check
