"""Speech -> FAP producer (paper sections 4 and 5).

``speech_to_fap(path_or_array)`` estimates FAPs 3, 6, 7, 12, 13 (and FAP 1 visemes) from
speech; ``SpeechToFap`` does the same in a stream (chunks of any size, at most two frames of
algorithmic latency). Modules: ``audio`` (the estimator's checks of speech audio: 16 kHz, rate, clipping),
``features`` (blocks, energy eq. 8, LPC by Levinson-Durbin; the compiled loop is in
``_blocks``), ``network`` (numpy inference of the 20-15-5 network and the optional viseme
head), ``postprocess`` (pauses, eq. 9 filter, FAPU), ``visemes`` (phone/viseme tables,
coarticulated targets, closed in pauses, FAP 1), ``corpus`` (training/evaluation data),
``train`` (torch, extra ``train``). Shipped weights and their model card: ``weights/``.
``files`` (``speech_file_to_stream``, what ``fapkit speech2fap`` runs) writes the frames of a
speech file to any stream format as they come, so memory stays flat.
"""
from .estimator import SpeechToFap, speech_to_fap

__all__ = ["SpeechToFap", "speech_to_fap"]
