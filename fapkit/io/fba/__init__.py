"""The binary MPEG-4 FBA bitstream (predictive FAP coding): encoder and decoder.

The syntax is the fapkit profile, ``spec/fba-bitstream.md`` (section names in the modules
refer to it). The package:

* ``_syntax``: every fixed-length field (start codes, plane headers, masks, quantiser,
  frame-rate and time-code fields, new bounds), declared once and read by both directions;
* ``_plan``: what an I-plane period is (quantisation, alphabets, models, high-level fields)
  and the encoder's choices (new bounds, RDO residuals);
* ``_encode`` / ``_decode``: the two directions; the arithmetic coder is ``io/_arith.py``.

Public API
----------
``encode_fba(seq, ...) -> bytes`` and ``decode_fba(data) -> FapSequence`` for bytes;
``write_fba`` / ``read_fba`` for paths and file objects (also ``fapkit.write(seq, "x.fba")``);
``FbaEncoder`` (streaming encoder, ``write(chunk)`` / ``close`` / ``abort``; the format's
``open_writer``) and ``FbaDecoder`` /
``iter_fba_frames`` (streaming decoder, one frame per plane, constant memory);
``reconstruct(seq, fap_quant)`` (what a decoder will reconstruct); ``stream_info(path)``.
"""
from __future__ import annotations

from .. import _arith  # noqa: F401  (fapkit.io.fba._arith: the coder, for tests and tools)
from ..registry import Format, register_format
from ._decode import (DEFAULT_MAX_FRAMES, _BitSource, _decode_file, _inspect,  # noqa: F401
                      FbaDecoder, decode_fba, iter_fba_frames, read_fba, stream_info)
from ._encode import FbaEncoder, encode_fba, reconstruct, write_fba
from ._syntax import (DEFAULT_FPS, END_CODE, MAX_FAP_QUANT, MAX_SKIP_FRAMES,  # noqa: F401
                      OBJECT_START_CODE, OLD_START_CODES, PLANE_START_CODE, rate_fields,
                      rate_value)

__all__ = ["encode_fba", "decode_fba", "read_fba", "write_fba", "FbaEncoder", "FbaDecoder",
           "iter_fba_frames", "reconstruct", "DEFAULT_MAX_FRAMES", "stream_info", "OBJECT_START_CODE",
           "PLANE_START_CODE", "END_CODE"]


# --------------------------------------------------------------------------- registry
def _sniff(head: bytes) -> bool:
    return head[:4] == OBJECT_START_CODE.to_bytes(4, "big")


def _reader(f, source=None, max_frames=DEFAULT_MAX_FRAMES, **kw):
    return _decode_file(f, source or "<stream>", max_frames)[0]


def _writer(seq, f, **kw):
    f.write(encode_fba(seq, **kw))


register_format(Format("fba", (".fba",), _sniff, _reader, _writer,
                       "MPEG-4 FBA bitstream (predictive FAP coding)", inspect=_inspect,
                       open_writer=FbaEncoder))
