"""Lip FAP targets of the phonetic estimator (fapkit/speech/visemes.py LIP_TARGETS,
lip_trajectories), checked on the generic head: /p b m/ close, /f v/ reach the upper teeth."""
import numpy as np
import pytest

from fapkit import spec
from fapkit.face import generic_head
from fapkit.speech import visemes as V
from fapkit.stream import normalization_scale

MOUTH = [spec.fap(n).index for n in (3, 6, 7, 12, 13)]
LIPS = [spec.fap(n).index for n in V.LIP_FAPS]


def _track(phones, fps=30.0):
    segs = V.phones_to_visemes(phones)
    t = np.arange(0, phones[-1][1], 1 / fps) + 0.5 / fps
    f5, _ = V.viseme_trajectories(segs, t)
    mouth = f5 * normalization_scale()[MOUTH]
    return t, mouth, V.lip_trajectories(segs, t, mouth[:, 0])


def _deform_all(mouth, lips):
    h = generic_head()
    out = []
    for m, lp in zip(mouth, lips):
        a = np.zeros(spec.NUM_FAPS)
        a[MOUTH], a[LIPS] = m, lp
        out.append(h.deform(a))
    return h, out


def test_table_covers_every_viseme_and_column():
    assert set(V.LIP_TARGETS) == set(V.VISEME_TARGETS)
    assert all(len(row) == len(V.LIP_FAPS) for row in V.LIP_TARGETS.values())
    m = V.lip_target_matrix()
    assert m.shape == (V.N_VISEMES, len(V.LIP_FAPS))
    assert not m[V.viseme_number("sil")].any()
    # rounding visemes protrude both lips (16, 17 forward); FF pulls the lower lip back
    for v in ("ou", "oh"):
        assert m[V.viseme_number(v), V.LIP_FAPS.index(16)] > 200
        assert m[V.viseme_number(v), V.LIP_FAPS.index(17)] > 200
    assert m[V.viseme_number("FF"), V.LIP_FAPS.index(16)] < -200


@pytest.mark.parametrize("cons", ["m", "b", "p"])
def test_bilabials_close_on_the_generic_head_while_the_jaw_is_open(cons):
    phones = [(0, 0.2, "pau"), (0.2, 0.4, "aa"), (0.4, 0.46, cons), (0.46, 0.66, "aa"),
              (0.66, 0.9, "pau")]
    t, mouth, lips = _track(phones)
    h, verts = _deform_all(mouth, lips)
    gap = np.array([np.linalg.norm(v[h.fp_vertex["2.2"]] - v[h.fp_vertex["2.3"]]) for v in verts])
    i = int(np.argmin(np.abs(t - 0.43)))
    assert mouth[i, 0] > 50            # the jaw is still open there (coarticulation)
    # the measure: within 20 % of neutral (0) -> the clip's 95th percentile gap
    assert gap[i] < 0.2 * np.percentile(gap, 95)


def test_labiodentals_bring_the_lower_lip_to_the_upper_teeth():
    phones = [(0, 0.2, "pau"), (0.2, 0.4, "ae"), (0.4, 0.5, "f"), (0.5, 0.7, "aa"),
              (0.7, 0.9, "pau")]
    t, mouth, lips = _track(phones)
    h, verts = _deform_all(mouth, lips)
    i = int(np.argmin(np.abs(t - 0.45)))
    teeth = h.feature_points["9.10"]
    neutral = np.linalg.norm(h.feature_points["2.3"] - teeth)
    assert np.linalg.norm(verts[i][h.fp_vertex["2.3"]] - teeth) < 0.35 * neutral


def test_lips_are_neutral_in_pauses():
    phones = [(0, 0.3, "pau"), (0.3, 0.5, "uw"), (0.5, 0.56, "m"), (0.56, 0.8, "ow"),
              (0.8, 1.3, "pau")]
    t, _, lips = _track(phones)
    assert np.abs(lips[(t < 0.3) | (t > 0.8)]).max() == 0.0
    assert np.abs(lips[(t > 0.35) & (t < 0.75)]).max() > 100
