"""Video -> FAP producer (paper section 3): green markers, tracking, the linear iterative
estimator of eq. 7, and video/frame-folder input.

    from fapkit.video import estimate_video
    seq, diag = estimate_video("take.mp4", camera="camera.json")
"""
from .estimate import DEFAULT_FAPS, Estimator, HeadState, MarkerModel, parse_faps
from .markers import (MarkerLayout, auto_thresholds, detect_in_windows, find_blobs, generic_layout,
                      make_generic_layout, marker_mask, read_layout)
from .tracking import Tracker, VideoDiagnostics, estimate_video

__all__ = ["DEFAULT_FAPS", "Estimator", "HeadState", "MarkerModel", "MarkerLayout", "Tracker",
           "VideoDiagnostics", "auto_thresholds", "detect_in_windows", "estimate_video", "find_blobs",
           "generic_layout", "make_generic_layout", "marker_mask", "parse_faps", "read_layout"]
