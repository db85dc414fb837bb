"""Helpers shared by the tests of the viseme-curve and mouth-cue formats."""
import numpy as np

from fapkit import spec
from fapkit.stream import FapSequence


def random_visemes(n=200, seed=0, run=6, fps=30.0):
    """A FAP 1 stream (frames 0..n-1): runs of ``run`` frames of one viseme_select1, a random
    viseme_select2 and a blend of 32..63 (select1 the heavier), seeded."""
    rng = np.random.default_rng(seed)
    f = np.zeros((n, 4), np.int32)
    f[:, 0] = np.repeat(rng.integers(0, spec.NUM_VISEMES, n // run + 1), run)[:n]
    f[:, 1] = rng.integers(0, spec.NUM_VISEMES, n)
    f[:, 2] = rng.integers(32, 64, n)
    return FapSequence.from_tracks({}, fps, viseme=f)
