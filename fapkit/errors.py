"""One exception and warning tree for fapkit.

Every error fapkit raises is a ``FapkitError``; each subclass also inherits the built-in
exception it resembles, so ``except ValueError`` keeps working for callers who do not know
fapkit. Messages say what was expected and where (file, line, plane, bit offset).
"""
from __future__ import annotations


class FapkitError(Exception):
    """Root of all fapkit errors."""


class ArgumentError(FapkitError, ValueError):
    """bad argument value"""


class DecodeError(FapkitError, ValueError):
    """Input bytes or text that do not follow the format.

    Attributes
    ----------
    source : str or None
        File name (or ``"<stream>"``) the input came from.
    line : int or None
        1-based line number for text formats.
    plane : int or None
        0-based plane index for the binary bitstream.
    bit_offset : int or None
        Bit offset from the start of the bitstream.
    partial : object or None
        What was decoded before the error (for the bitstream: a FapSequence of the planes
        decoded so far), so nothing is lost.
    """

    def __init__(self, message: str, *, source: str | None = None, line: int | None = None,
                 plane: int | None = None, bit_offset: int | None = None, partial=None):
        where = []
        if source:
            where.append(str(source))
        if line is not None:
            where.append(f"line {line}")
        if plane is not None:
            where.append(f"plane {plane}")
        if bit_offset is not None:
            where.append(f"bit {bit_offset}")
        self.reason = message
        self.source, self.line, self.plane, self.bit_offset = source, line, plane, bit_offset
        self.partial = partial
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class TruncatedStreamError(DecodeError, EOFError):
    """The input ended before the format said it would."""


class EncodeError(FapkitError, ValueError):
    """A sequence cannot be written in the requested format (names FAP, frame and value)."""


class FapRangeError(EncodeError):
    """A FAP value lies outside what the target format or bitstream can carry."""


class UnknownFormatError(FapkitError, ValueError):
    """No registered format matches a file's content or extension."""


class SpecLookupError(FapkitError, KeyError):
    """A FAP, feature point, FAPU, viseme or expression that the standard does not define."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else ""


class MissingDependencyError(FapkitError, ImportError):
    """An optional dependency is missing; the message names the extra to install."""

    def __init__(self, package: str, extra: str, purpose: str = ""):
        self.package, self.extra = package, extra
        what = f" for {purpose}" if purpose else ""
        super().__init__(f"{package} is needed{what}: pip install 'fapkit[{extra}]'")


class FaceModelError(FapkitError, ValueError):
    """A head model or feature-point file that cannot be used (missing points, bad FAPU)."""


class FapkitWarning(UserWarning):
    """Root of fapkit's warnings: something was tolerated, and this says what."""


class FormatWarning(FapkitWarning):
    """Input deviates from the canonical form of its format but was read unambiguously."""


class RangeWarning(FapkitWarning):
    """A value lies outside a default or typical range but could still be handled."""


class AudioWarning(FapkitWarning):
    """Audio input was converted or looks suspicious (stereo mixed down, resampled, clipped)."""


class MarkerWarning(FapkitWarning):
    """Marker detection tolerated something (thresholds far from the frame, blobs missing)."""
