"""Numpy inference of the paper's feed-forward network (section 5: layers of 20, 15 and 5).

The network maps the standardised block features (11 per block: energy and 10 LPC
coefficients, section 4; with the optional context extension, the features of neighbouring
blocks stacked) through two tanh hidden layers and a tanh output layer to the five mouth FAPs
3, 6, 7, 12, 13 in the paper's normalisation: [-1, 1] of each FAP's typical range, halved
(section 4: "further divided by 2 to avoid a saturation of the output neurons").

Weights live in a ``.npz`` file (``fapkit/speech/weights/``) with the standardisation
statistics and the settings the model was trained with, so that a file is self-describing.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FapkitError
from .features import N_FEATURES

#: The FAPs the network estimates (paper table 1), 1-based numbers.
OUTPUT_FAPS = (3, 6, 7, 12, 13)
#: The paper's hidden layer sizes (section 5).
PAPER_HIDDEN = (20, 15)
#: Shipped weights (fapkit/speech/weights/MODEL_CARD.md): the paper's configuration (11 inputs)
#: and the context extension (the default: better on every evaluation set, same latency budget).
SHIPPED_WEIGHTS = {"paper": "speech_paper.npz", "context": "speech_context.npz"}
DEFAULT_WEIGHTS = "context"


@dataclass
class Network:
    """A trained estimator: layer weights plus input statistics and context.

    Attributes
    ----------
    weights : list of ndarray, float64 (in, out)
    biases : list of ndarray, float64 (out,)
    mean, std : ndarray, float64 (11,)
        Per-feature standardisation (applied before stacking context).
    past, future : int
        Blocks of context before and after the current block (0, 0 is the paper's network).
    input_kind : str
        "lpc": energy + a_1..a_10 (the paper's inputs); "reflection": energy + the
        reflection coefficients k_1..k_10 of the same Levinson recursion (an extension: the
        k's are bounded and vary smoothly with the vocal tract shape).
    viseme_weights, viseme_biases : list of ndarray, float64
        Optional viseme classifier head on the same inputs (15 softmax outputs, FAP 1);
        empty when the weights have none.
    meta : dict
        Free-form description (data, date, metrics) from the training run.
    """

    weights: list
    biases: list
    mean: np.ndarray
    std: np.ndarray
    past: int = 0
    future: int = 0
    meta: dict = field(default_factory=dict)
    input_kind: str = "lpc"
    viseme_weights: list = field(default_factory=list)
    viseme_biases: list = field(default_factory=list)

    @property
    def has_viseme_head(self) -> bool:
        return bool(self.viseme_weights)

    def viseme_probabilities(self, x: np.ndarray) -> np.ndarray:
        """Viseme head (tanh hidden layers, softmax output) on stacked standardised inputs.

        Returns float64 (n, 15): probability of each viseme number 0..14.
        """
        h = np.asarray(x, np.float64)
        last = len(self.viseme_weights) - 1
        for i, (W, b) in enumerate(zip(self.viseme_weights, self.viseme_biases)):
            h = h @ W + b
            if i < last:
                h = np.tanh(h)
        h = h - h.max(axis=1, keepdims=True)
        e = np.exp(h)
        return e / e.sum(axis=1, keepdims=True)

    @property
    def feature_key(self) -> str:
        """Key of the FeatureExtractor output this network reads."""
        return "inputs" if self.input_kind == "lpc" else "inputs_reflection"

    @property
    def n_inputs(self) -> int:
        return N_FEATURES * (1 + self.past + self.future)

    def check(self) -> None:
        """Raise FapkitError when shapes do not chain or do not match the context."""
        if len(self.weights) != len(self.biases) or not self.weights:
            raise FapkitError("network: need one bias per weight matrix")
        if self.weights[0].shape[0] != self.n_inputs:
            raise FapkitError(f"network: first layer takes {self.weights[0].shape[0]} inputs, "
                              f"context ({self.past}, {self.future}) gives {self.n_inputs}")
        for W, b in zip(self.weights, self.biases):
            if W.ndim != 2 or b.shape != (W.shape[1],):
                raise FapkitError(f"network: layer shapes {W.shape} / {b.shape} do not match")
        for W0, W1 in zip(self.weights, self.weights[1:]):
            if W0.shape[1] != W1.shape[0]:
                raise FapkitError(f"network: layer of {W0.shape[1]} outputs feeds {W1.shape[0]}")
        if self.viseme_weights:
            if (self.viseme_weights[0].shape[0] != self.n_inputs
                    or self.viseme_weights[-1].shape[1] != 15
                    or len(self.viseme_weights) != len(self.viseme_biases)):
                raise FapkitError("network: viseme head must map the inputs to 15 visemes")
        if self.weights[-1].shape[1] != len(OUTPUT_FAPS):
            raise FapkitError(f"network: last layer must give {len(OUTPUT_FAPS)} outputs")
        if self.input_kind not in ("lpc", "reflection"):
            raise FapkitError(f"network: unknown input kind {self.input_kind!r}")
        if self.mean.shape != (N_FEATURES,) or self.std.shape != (N_FEATURES,):
            raise FapkitError("network: mean/std must have shape (11,)")

    def standardise(self, inputs: np.ndarray) -> np.ndarray:
        """(n, 11) raw features -> standardised, float64."""
        return (np.asarray(inputs, np.float64) - self.mean) / self.std

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Run the layers on stacked standardised inputs.

        Parameters
        ----------
        x : ndarray, float (n, n_inputs)

        Returns
        -------
        ndarray, float64 (n, 5)
            Halved normalised FAPs 3, 6, 7, 12, 13 (tanh outputs in (-1, 1)).
        """
        h = np.asarray(x, np.float64)
        for W, b in zip(self.weights, self.biases):
            h = np.tanh(h @ W + b)
        return h

    def save(self, path) -> None:
        """Write the ``.npz`` (via a temp file renamed into place)."""
        from .._files import atomic_output

        arrays = {"mean": self.mean, "std": self.std,
                  "context": np.array([self.past, self.future], np.int64),
                  "input_kind": np.array(self.input_kind),
                  "meta": np.array(json.dumps(self.meta, sort_keys=True))}
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"W{i}"] = W
            arrays[f"b{i}"] = b
        for i, (W, b) in enumerate(zip(self.viseme_weights, self.viseme_biases)):
            arrays[f"VW{i}"] = W
            arrays[f"Vb{i}"] = b
        with atomic_output(path) as f:
            np.savez(f, **arrays)


def load_network(weights=None) -> Network:
    """Load weights.

    ``None``/``"default"`` -> the shipped default (``"context"``); ``"paper"`` -> the paper's
    11-input network; ``"context"`` -> the context extension (2 past + 1 future block of
    reflection-coefficient features); a Network is returned as is; anything else is a path to
    a ``.npz`` written by ``fapkit train``.
    """
    if isinstance(weights, Network):
        return weights
    if weights is None or weights == "default":
        weights = DEFAULT_WEIGHTS
    if isinstance(weights, str) and weights in SHIPPED_WEIGHTS:
        src = resources.files("fapkit.speech") / "weights" / SHIPPED_WEIGHTS[weights]
    else:
        src = Path(weights)
    try:
        with src.open("rb") as fh, np.load(fh, allow_pickle=False) as z:
            n_layers = sum(1 for k in z.files if k.startswith("W"))
            n_vis = sum(1 for k in z.files if k.startswith("VW"))
            net = Network([z[f"W{i}"].astype(np.float64) for i in range(n_layers)],
                          [z[f"b{i}"].astype(np.float64) for i in range(n_layers)],
                          z["mean"].astype(np.float64), z["std"].astype(np.float64),
                          int(z["context"][0]), int(z["context"][1]),
                          json.loads(str(z["meta"])) if "meta" in z.files else {},
                          str(z["input_kind"]) if "input_kind" in z.files else "lpc",
                          [z[f"VW{i}"].astype(np.float64) for i in range(n_vis)],
                          [z[f"Vb{i}"].astype(np.float64) for i in range(n_vis)])
    except FileNotFoundError:
        raise FapkitError(f"speech weights not found: {src}") from None
    except (KeyError, ValueError, OSError) as exc:
        raise FapkitError(f"{src}: not a fapkit speech weights file ({exc})") from None
    net.check()
    return net
