"""Optional dependencies fail with the extra to install."""
import sys

import pytest

from fapkit._optional import import_optional
from fapkit.errors import MissingDependencyError


def test_missing_optional_module_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "av", None)
    with pytest.raises(MissingDependencyError, match=r"av is needed for MP4 output: pip install 'fapkit\[video\]'"):
        import_optional("av", "video", "MP4 output")
    with pytest.raises(ImportError):           # still an ImportError for callers who expect one
        import_optional("av", "video", "MP4 output")


def test_present_module_is_returned():
    assert import_optional("json", "all", "nothing").dumps([1]) == "[1]"
