"""The standard's tables: generated module in sync, counts, look-ups, table facts."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from fapkit import spec
from fapkit.errors import SpecLookupError

ROOT = Path(__file__).resolve().parents[1]


def _gen_tables():
    sp = importlib.util.spec_from_file_location("gen_tables", ROOT / "tools" / "gen_tables.py")
    mod = importlib.util.module_from_spec(sp)
    sp.loader.exec_module(mod)
    return mod


def test_generated_tables_match_csv():
    gen = _gen_tables()
    assert (ROOT / "fapkit" / "_tables.py").read_text(encoding="utf-8") == gen.render()


def test_counts():
    assert len(spec.faps()) == 68
    assert len(spec.low_level_faps()) == 66
    assert len(spec.feature_points()) == 84
    assert [u.name for u in spec.fapus()] == ["IRISD", "ES", "ENS", "MNS", "MW", "AU"]
    assert len(spec.groups()) == 10
    assert len(spec.visemes()) == 15 and len(spec.expressions()) == 7


def test_groups_cover_all_faps_once():
    covered = [n for g in spec.groups() for n in g.faps]
    assert covered == list(range(1, 69))
    assert [len(g.faps) for g in spec.groups()] == [2, 16, 12, 8, 4, 5, 3, 10, 4, 4]
    for f in spec.faps():
        assert f.number in spec.group(f.group).faps


def test_feature_point_group_sizes():
    sizes = {}
    for p in spec.feature_points():
        sizes[p.group] = sizes.get(p.group, 0) + 1
    assert sizes == {2: 14, 3: 14, 4: 6, 5: 4, 6: 4, 7: 1, 8: 10, 9: 15, 10: 10, 11: 6}


def test_fap_lookup_by_number_name_alias():
    assert spec.fap(3).name == "open_jaw"
    assert spec.fap("open_jaw").number == 3
    assert spec.fap("OPEN_JAW").number == 3
    assert spec.fap("3").number == 3
    assert spec.fap("stretch_l_corner").number == 6      # BIFS alias
    assert spec.fap(np.int64(48)).name == "head_pitch"
    assert spec.fap(68).name == "pull_r_ear"


@pytest.mark.parametrize("key, message", [
    (0, "no FAP number 0"), (69, "no FAP number 69"), ("open_jw", "no FAP named 'open_jw'"),
    ("jaw", "did you mean open_jaw"), (True, "not bool"), (1.5, "not float")])
def test_fap_lookup_errors(key, message):
    with pytest.raises(SpecLookupError, match=message):
        spec.fap(key)


def test_table_facts_from_reference():
    jaw = spec.fap("open_jaw")
    assert (jaw.unit, jaw.uni_bi, jaw.direction, jaw.group, jaw.feature_points) == ("MNS", "U", "down", 2, ("2.1",))
    assert jaw.quant_step == 4 and (jaw.i_min, jaw.i_max, jaw.p_min, jaw.p_max) == (-1080, 1080, -360, 360)
    assert jaw.i_range_fapu == (-4320, 4320)
    assert jaw.direction_vector == (0.0, -1.0, 0.0)
    assert spec.fap("stretch_l_cornerlip").direction_vector == (1.0, 0.0, 0.0)   # face's own left = +x
    assert spec.fap("stretch_r_cornerlip").direction_vector == (-1.0, 0.0, 0.0)
    assert spec.fap("tongue_roll").feature_points == ("6.3", "6.4")
    assert spec.fap("pull_l_ear").feature_points == ("10.3",)
    assert spec.fap("close_t_l_eyelid").unit == "IRISD"
    assert spec.fap("head_yaw").is_rotation and spec.fap("head_yaw").direction_vector == (1.0, 0.0, 0.0)
    assert spec.fap("dilate_l_pupil").direction_vector is None
    assert spec.fap("yaw_r_eyeball").direction == "left"
    assert spec.fap("head_pitch").carriable_fapu == 1860 * 170


def test_every_low_level_fap_is_consistent():
    units = {"IRISD", "ES", "ENS", "MNS", "MW", "AU"}
    for f in spec.low_level_faps():
        assert f.unit in units and f.uni_bi in ("U", "B")
        assert f.quant_step >= 1
        assert f.i_min == -f.i_max and f.p_min == -f.p_max and 0 < f.p_max <= f.i_max
        assert f.i_max <= spec.MAX_BOUND_STEPS
        assert f.typical_min < f.typical_max
        for p in f.feature_points:
            assert f.number in spec.feature_point(p).moved_by
        assert (f.direction_vector is None) == (f.direction in ("growing", "concave upward"))


def test_feature_point_and_fapu_lookups():
    assert spec.feature_point("2.1").description.startswith("bottom of the chin")
    assert sorted(spec.feature_points(), key=lambda p: p.key)[-1].name == "11.6"
    assert sorted(["2.10", "x", "11.1", "2.9"], key=spec.feature_point_key) == ["2.9", "2.10", "11.1", "x"]
    with pytest.raises(SpecLookupError, match="no feature point '12.1'"):
        spec.feature_point("12.1")
    mns = spec.fapu("mns")
    assert (mns.point_a, mns.point_b, mns.axis, mns.divisor) == ("9.15", "2.2", "y", 1024)
    with pytest.raises(SpecLookupError, match="no FAPU"):
        spec.fapu("XYZ")


def test_visemes_expressions_fields():
    assert spec.viseme(0).name == "sil" and spec.viseme("aa").number == 10
    assert spec.viseme("pp").number == 1
    assert spec.expression("joy").number == 1 and spec.expression(6).name == "surprise"
    with pytest.raises(SpecLookupError, match="visemes are numbered 0..14"):
        spec.viseme(15)
    assert [f.name for f in spec.high_level_fields(1)] == [
        "viseme_select1", "viseme_select2", "viseme_blend", "viseme_def"]
    assert [f.name for f in spec.high_level_fields(2)] == [
        "expression_select1", "expression_intensity1", "expression_select2",
        "expression_intensity2", "init_face", "expression_def"]
    with pytest.raises(SpecLookupError):
        spec.high_level_fields(3)


def test_columns_are_read_only_arrays():
    q = spec.quant_steps()
    assert q.shape == (68,) and q[2] == 4 and q[47] == 170
    with pytest.raises(ValueError):
        q[2] = 5
    with pytest.raises(SpecLookupError):
        spec.bound_column("nonsense")


def test_high_level_field_by_name():
    f = spec.high_level_field("viseme_blend")
    assert (f.fap, f.index, f.min, f.max) == (1, 2, 0, 63)
    assert spec.high_level_field("expression_intensity2") == spec.high_level_fields(2)[3]
    with pytest.raises(SpecLookupError, match="no high-level field 'blend'"):
        spec.high_level_field("blend")
