"""Which frame rates each part of fapkit accepts: one table, one check, one message.

A ``FapSequence`` holds any positive, finite rate (a stream is data, whatever its header says).
The parts that turn a rate into work have narrower ranges, all declared here:

========== ================ ======================================================================
part       range (fps)      why
========== ================ ======================================================================
reader     0.1 .. 1000      a rate outside is most likely a broken header: the text reader warns
                            (and reads the file) rather than refuses
render     0.01 .. 1000     output frames are held copies: above 1000 fps a rate only multiplies
                            identical frames; below 0.01 fps one frame lasts over 100 s (a GIF
                            frame's delay field holds at most 655 s) and frame counts overflow
speech     1 .. 200         one analysis block is 1/fps s of 16 kHz audio: at 200 fps it is 80
                            samples, 8 times the LPC order; at higher rates blocks shrink towards
                            a single sample (no spectrum left to estimate); below 1 fps one block
                            spans several phonemes
========== ================ ======================================================================

The bitstream's limit (what the FBA frame-rate fields can carry) belongs to the FBA codec, which
adds its own entry with ``register_rate_range`` instead of repeating a number here
(``register_rate_range("bitstream", low, high, "the FBA frame-rate fields")``).

Messages never echo a rate of hundreds of digits whole (``rate_text``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ArgumentError

__all__ = ["RateRange", "FRAME_RATES", "register_rate_range", "check_frame_rate", "rate_problem",
           "rate_text"]

#: Longest rate text echoed whole in a message.
_ECHO_CHARS = 24


def rate_text(value) -> str:
    """A rate as it goes into a message: its text (or ``%g``), shortened when very long."""
    text = value if isinstance(value, str) else (f"{value:g}" if isinstance(value, float)
                                                 else str(value))
    text = text.strip()
    if len(text) > _ECHO_CHARS:
        return f"{text[:12]}...({len(text)} characters)"
    return text


def _as_float(value) -> float:
    """``float(value)`` for numbers and numeric text; nan for anything else (no OverflowError
    for huge integers: ``float(10**400)`` overflows, ``float('1' * 400)`` is inf)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf
    except (TypeError, ValueError):
        return math.nan


def rate_problem(fps) -> str | None:
    """Why ``fps`` is no frame rate at all (not a number, not finite, not positive: what no
    part accepts and ``FapSequence`` should not hold), or ``None``."""
    v = _as_float(fps)
    if math.isnan(v):
        return f"frame rate {rate_text(fps)} is not a number"
    if not math.isfinite(v):
        return f"frame rate {rate_text(fps)} is not a finite number"
    if v <= 0:
        return f"frame rate {rate_text(fps)} is not positive"
    return None


@dataclass(frozen=True)
class RateRange:
    """The frame rates one part accepts, both ends included.

    Attributes
    ----------
    part : str, the key in ``FRAME_RATES``
    low, high : float, frames per second
    what : str, whose range it is, as a message says it ("the range of rendering")
    """

    part: str
    low: float
    high: float
    what: str

    def __contains__(self, fps) -> bool:
        v = _as_float(fps)
        return math.isfinite(v) and self.low <= v <= self.high

    def problem(self, fps) -> str | None:
        """Why ``fps`` is not in this range (a phrase), or ``None`` when it is."""
        problem = rate_problem(fps)
        if problem is None and fps not in self:
            problem = (f"frame rate {rate_text(fps)} fps is outside the range of {self.what} "
                       f"({self.low:g} to {self.high:g} fps)")
        return problem

    def check(self, fps, source: str | None = None, error=ArgumentError) -> float:
        """``fps`` as a float, or ``error`` (one line, prefixed with ``source``) when it is
        outside the range."""
        problem = self.problem(fps)
        if problem is not None:
            raise error(f"{source}: {problem}" if source else problem)
        return float(fps)


#: Frame-rate ranges by part (see the module docstring for the reasons).
FRAME_RATES: dict = {}


def register_rate_range(part: str, low: float, high: float, what: str) -> RateRange:
    """Add (or replace) a part's range, e.g. the FBA codec's "bitstream"; returns it."""
    FRAME_RATES[part] = RateRange(part, float(low), float(high), what)
    return FRAME_RATES[part]


register_rate_range("reader", 0.1, 1000.0, "plausible FAP streams")
register_rate_range("render", 0.01, 1000.0, "rendering")
register_rate_range("speech", 1.0, 200.0, "the speech estimator")


def check_frame_rate(part: str, fps, source: str | None = None, error=ArgumentError) -> float:
    """``FRAME_RATES[part].check(fps, source, error)``."""
    return FRAME_RATES[part].check(fps, source, error)
