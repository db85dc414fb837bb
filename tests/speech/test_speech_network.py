"""The numpy MLP (fapkit/speech/network.py) against a plain reference computation."""
import math

import numpy as np
import pytest

from fapkit.errors import FapkitError
from fapkit.speech.network import OUTPUT_FAPS, Network, load_network


def _random_net(rng, past=0, future=0, hidden=(20, 15)):
    sizes = [11 * (1 + past + future), *hidden, 5]
    W = [rng.standard_normal((a, b)) / math.sqrt(a) for a, b in zip(sizes, sizes[1:])]
    b = [rng.standard_normal(s) * 0.1 for s in sizes[1:]]
    return Network(W, b, rng.standard_normal(11), rng.uniform(0.5, 2, 11), past, future,
                   {"note": "test"})


def _reference(net, x):
    """Scalar loops: y_j = tanh(sum_i x_i W_ij + b_j), layer by layer."""
    out = []
    for row in x:
        h = list(row)
        for W, b in zip(net.weights, net.biases):
            h = [math.tanh(sum(h[i] * W[i, j] for i in range(len(h))) + b[j])
                 for j in range(W.shape[1])]
        out.append(h)
    return np.array(out)


def test_forward_equals_reference():
    rng = np.random.default_rng(0)
    net = _random_net(rng)
    x = rng.standard_normal((7, 11))
    assert np.allclose(net.forward(x), _reference(net, x), atol=1e-12)
    assert net.forward(x).shape == (7, len(OUTPUT_FAPS))


def test_standardise():
    rng = np.random.default_rng(1)
    net = _random_net(rng)
    x = rng.standard_normal((4, 11))
    assert np.allclose(net.standardise(x), (x - net.mean) / net.std)


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    net = _random_net(rng, past=2, future=1)
    net.input_kind = "reflection"
    p = tmp_path / "w.npz"
    net.save(p)
    back = load_network(p)
    assert (back.past, back.future, back.input_kind, back.meta) == (2, 1, "reflection", {"note": "test"})
    x = rng.standard_normal((3, 44))
    assert np.array_equal(back.forward(x), net.forward(x))


def test_shipped_weights_are_the_papers_shape():
    net = load_network("paper")
    assert [W.shape for W in net.weights] == [(11, 20), (20, 15), (15, 5)]
    assert (net.past, net.future, net.input_kind) == (0, 0, "lpc")
    ctx = load_network("context")
    assert ctx.future <= 1 and ctx.n_inputs == 11 * (1 + ctx.past + ctx.future)
    assert load_network(None).weights[0].shape == ctx.weights[0].shape      # the default
    assert net.has_viseme_head and ctx.has_viseme_head


def test_bad_weights(tmp_path):
    with pytest.raises(FapkitError, match="speech weights not found"):
        load_network(tmp_path / "missing.npz")
    p = tmp_path / "bad.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(FapkitError, match="not a fapkit speech weights file"):
        load_network(p)
    rng = np.random.default_rng(3)
    net = _random_net(rng)
    net.past = 1
    with pytest.raises(FapkitError, match="first layer takes 11 inputs"):
        net.check()


def test_viseme_head_softmax_and_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    net = _random_net(rng)
    net.viseme_weights = [rng.standard_normal((11, 24)), rng.standard_normal((24, 15))]
    net.viseme_biases = [rng.standard_normal(24), rng.standard_normal(15)]
    net.check()
    x = rng.standard_normal((6, 11))
    p = net.viseme_probabilities(x)
    logits = np.tanh(x @ net.viseme_weights[0] + net.viseme_biases[0]) @ net.viseme_weights[1] \
        + net.viseme_biases[1]
    ref = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    assert np.allclose(p, ref) and np.allclose(p.sum(axis=1), 1)
    net.save(tmp_path / "v.npz")
    back = load_network(tmp_path / "v.npz")
    assert back.has_viseme_head and np.array_equal(back.viseme_probabilities(x), p)


def test_fap1_from_probabilities():
    from fapkit.speech.visemes import fap1_from_probabilities
    p = np.zeros((3, 15))
    p[0, 10], p[0, 4] = 0.6, 0.2          # aa, then DD
    p[1, 1] = 1.0
    p[2, 12] = 1.0
    f = fap1_from_probabilities(p, pause=np.array([False, False, True]))
    assert f[0].tolist() == [10, 4, round(63 * 0.6 / 0.8), 0]
    assert f[1, 0] == 1 and f[1, 2] == 63
    assert f[2].tolist() == [0, 0, 63, 0]
