"""validate(): each check, driven by the tables."""
from pathlib import Path

import numpy as np
import pytest

from fapkit import FapSequence, FapuValues, validate
from fapkit.validate import ERROR, INFO, WARNING, has_errors


def _kinds(findings):
    return [(f.severity, f.fap, f.message.split(" ")[0]) for f in findings]


def _only(findings, severity):
    return [f for f in findings if f.severity == severity]


def test_clean_stream_has_no_errors_or_warnings():
    s = FapSequence.from_tracks({"open_jaw": np.linspace(0, 800, 50), 6: np.zeros(50)}, fps=25)
    found = validate(s)
    assert _only(found, ERROR) == [] and _only(found, WARNING) == []


def test_uncarriable_value_is_an_error():
    s = FapSequence.from_tracks({"open_jaw": [0, 1860 * 4 + 1, 9000]}, fps=25)
    errs = _only(validate(s), ERROR)
    assert len(errs) == 1 and errs[0].fap == 3 and errs[0].frame == 1 and errs[0].count == 2
    assert "7440" in errs[0].message and has_errors(validate(s))


def test_outside_default_i_range_and_typical_range_warn():
    # stretch_l_cornerlip: step 2, I-range +-600 steps = +-1200 FAPU, typical +-600
    s = FapSequence.from_tracks({"stretch_l_cornerlip": [700, 1300]}, fps=25)
    w = _only(validate(s), WARNING)
    msgs = [f.message for f in w]
    assert any("outside the default I-frame range -1200..1200" in m for m in msgs)
    assert any("outside the typical range -600..600" in m for m in msgs)
    typical = [f for f in w if "typical" in f.message][0]
    assert typical.frame == 0 and typical.count == 2


def test_negative_unidirectional_warns():
    s = FapSequence.from_tracks({"open_jaw": [10, -10]}, fps=25)
    w = [f for f in validate(s) if "unidirectional" in f.message]
    assert len(w) == 1 and w[0].frame == 1 and w[0].severity == WARNING


def test_viseme_and_expression_fields_out_of_range():
    s = FapSequence.from_tracks({}, fps=25, viseme=np.array([[15, 0, 63, 0]]),
                                expression=np.array([[1, 64, 0, 0, 0, 2]]))
    errs = _only(validate(s), ERROR)
    names = sorted(f.message.split(" ")[0] for f in errs)
    assert names == ["expression_def", "expression_intensity1", "viseme_select1"]


def test_frame_numbers_and_frame_rate():
    mask = np.zeros((3, 68), bool)
    s = FapSequence(0.0, [0, 2, 2], mask, np.zeros((3, 68)))
    errs = _only(validate(s), ERROR)
    assert any("frame rate 0" in f.message for f in errs)
    assert any("must increase: 2 is followed by 2" in f.message for f in errs)
    gaps = [f for f in validate(FapSequence(25, [0, 5], np.zeros((2, 68), bool), np.zeros((2, 68))))
            if f.severity == INFO]
    assert any("skip from 0 to 5" in f.message for f in gaps)


def test_unnormalised_stream_is_flagged():
    rng = np.random.default_rng(0)
    s = FapSequence.from_tracks({k: rng.uniform(-2, 2, 40) for k in (3, 4, 5, 6)}, fps=25)
    assert any("looks unnormalised" in f.message for f in validate(s))


def test_face_checks_fapu_and_motion():
    face = FapuValues.from_distances(IRISD0=12, ES0=64, ENS0=40, MNS0=30, MW0=52)
    s = FapSequence.from_tracks({"open_jaw": [0, 512], "head_yaw": [0, 20000]}, fps=25)
    found = validate(s, face)
    jaw = [f for f in found if f.fap == 3 and "model units" in f.message][0]
    assert "15 model units" in jaw.message and "23.4% of ES0" in jaw.message
    yaw = [f for f in found if f.fap == 49][0]
    assert "11.5 degrees" in yaw.message
    bad = FapuValues.from_distances(IRISD0=12, ES0=-64, ENS0=40, MNS0=30, MW0=52)
    assert any("ES = " in f.message and f.severity == ERROR for f in validate(s, bad))
    huge = FapSequence.from_tracks({"open_jaw": [4000]}, fps=25)
    assert any("more than a face" in f.message for f in validate(huge, face))


def test_face_as_feature_point_dict():
    pts = {"3.1": (32, 46, 0), "3.3": (32, 34, 0), "3.5": (32, 40, 5), "3.6": (-32, 40, 5),
           "9.15": (0, 0, 20), "2.2": (0, -20, 15), "8.3": (25, -22, 10), "8.4": (-25, -22, 10)}
    s = FapSequence.from_tracks({"open_jaw": [100]}, fps=25)
    assert any("FAPU distances" in f.message for f in validate(s, pts))


def test_finding_text_and_dict():
    s = FapSequence.from_tracks({"open_jaw": [-5]}, fps=25)
    f = [f for f in validate(s) if "unidirectional" in f.message][0]
    assert str(f).startswith("warning: frame 0, FAP 3 open_jaw: negative value -5")
    assert f.to_dict()["fap_name"] == "open_jaw"


CORPUS = Path(__file__).resolve().parents[2] / "shared" / "fap_corpus"


@pytest.mark.skipif(not CORPUS.is_dir(), reason="../shared/fap_corpus not present")
def test_corpus_validates_with_only_the_known_metaface_errors():
    import warnings

    import fapkit
    from fapkit.errors import FormatWarning
    errors = {}
    for path in sorted(CORPUS.glob("*.fap")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FormatWarning)
            seq = fapkit.read(path)
        errs = [f for f in validate(seq) if f.severity == ERROR]
        if errs:
            errors[path.name] = [(f.frame, f.fap, f.message.split(" ")[0], f.count) for f in errs]
    # MetaFace writes expression intensities of -1 in frames 615.. (4 frames); nothing else is wrong.
    assert errors == {"simonbeard_metaface__FestivalNLP_data_th-example.fap": [
        (615, 2, "expression_intensity1", 4), (615, 2, "expression_intensity2", 4)]}
