"""Viseme targets and coarticulation (fapkit/speech/visemes.py), with known answers."""
import numpy as np
import pytest

from fapkit.speech import corpus, visemes as V

AA = np.array([0.55, 0.08, 0.08, 0.00, 0.00])       # VISEME_TARGETS["aa"] as 5 FAPs


def test_one_long_vowel_reaches_its_target_without_closure():
    t = np.linspace(0.1, 0.9, 9)
    fap, vis = V.viseme_trajectories([(0.0, 1.0, "aa")], t, pause_closure=0)
    assert np.allclose(fap, AA) and (vis == V.viseme_number("aa")).all()


def test_blend_of_two_segments_by_dominance():
    # at t = 0.5 s, 0.25 s from each segment's flat middle half: equal distances, so the
    # mouth is the dominance-weighted mean of the targets (aa 1.0, PP 1.5)
    seg = [(0.0, 0.5, "aa"), (0.5, 1.0, "PP")]
    fap, _ = V.viseme_trajectories(seg, np.array([0.5]), pause_closure=0)
    pp = np.array([0.02, -0.05, -0.05, 0.0, 0.0])
    assert np.allclose(fap[0], (1.0 * AA + 1.5 * pp) / 2.5)


@pytest.mark.parametrize("ramp", [0.04, 0.08, 0.12])
def test_pause_closure_closes_the_mouth_throughout_a_pause(ramp):
    seg = [(0.0, 0.3, "sil"), (0.3, 1.3, "aa"), (1.3, 1.6, "sil")]
    t = np.arange(0.0, 1.6, 0.001)
    fap, vis = V.viseme_trajectories(seg, t, pause_closure=ramp)
    legacy, _ = V.viseme_trajectories(seg, t, pause_closure=0)
    silent = vis == V.viseme_number("sil")
    assert silent.sum() > 500
    assert np.all(fap[silent] == 0.0)                    # neutral in the whole pause
    far = (t > 0.3 + ramp) & (t < 1.3 - ramp)
    assert np.array_equal(fap[far], legacy[far])         # speech away from pauses unchanged
    # smoothstep(1/2) = 1/2 halfway through the ramp
    k = int(np.argmin(np.abs(t - (0.3 + ramp / 2))))
    assert fap[k, 0] == pytest.approx(0.5 * legacy[k, 0], rel=1e-6)
    # smooth: at 1 ms spacing no step comes near a jump from open (0.55) to closed
    assert np.abs(np.diff(fap[:, 0])).max() < 0.02


def test_short_phones_keep_the_mouth_open_into_a_pause_without_closure():
    seg = [(0.0, 0.15, "sil"), (0.15, 0.35, "aa"), (0.35, 0.5, "sil")]
    t = np.arange(0.0, 0.5, 0.001)
    legacy, vis = V.viseme_trajectories(seg, t, pause_closure=0)
    fap, _ = V.viseme_trajectories(seg, t)
    silent = vis == V.viseme_number("sil")
    assert np.abs(legacy[silent, 0]).max() > 0.1         # the blend's tails reach into the pause
    assert np.all(fap[silent] == 0.0)


def test_pause_closure_before_the_first_and_after_the_last_segment():
    t = np.array([0.05, 0.5, 1.2])
    fap, vis = V.viseme_trajectories([(0.1, 1.1, "aa")], t)
    assert np.all(fap[[0, 2]] == 0) and np.allclose(fap[1], AA)
    assert vis.tolist() == [0, V.viseme_number("aa"), 0]


def test_targets_for_silent_frames_are_neutral():
    phones = [(0.0, 0.4, "pau"), (0.4, 0.6, "m"), (0.6, 0.9, "aa"), (0.9, 1.3, "pau")]
    tg = corpus.targets_for(phones, 16000 * 13 // 10)
    assert len(tg["fap"]) == 39
    assert np.all(tg["fap"][tg["silent"]] == 0) and tg["silent"].sum() == 24
    old = corpus.targets_for(phones, 16000 * 13 // 10, pause_closure=0)
    assert np.abs(old["fap"][tg["silent"], 0]).max() > 0.05   # the first model's tails


def test_fap1_from_probabilities_presses_the_lips_where_pp_is_likely_enough():
    from fapkit.speech import visemes as V
    pp, aa = V.viseme_number("PP"), V.viseme_number("aa")
    prob = np.zeros((3, 15))
    prob[:, aa] = 0.7
    prob[:, pp] = [0.05, 0.2, 0.2]
    out = V.fap1_from_probabilities(prob, np.array([False, False, True]), pp_min=0.15)
    assert out[0, 0] == aa                                   # under pp_min: the most probable
    assert out[1, 0] == pp and out[1, 2] == 63               # PP alone
    assert out[2, 0] == V.viseme_number("sil")               # a pause stays a pause
    assert np.array_equal(V.fap1_from_probabilities(prob), V.fap1_from_probabilities(prob, None, None))
