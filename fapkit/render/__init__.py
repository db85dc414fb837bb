"""fapkit's software renderer: a compiled z-buffer rasterizer and image/video writers.

``Renderer`` draws meshes (``raster.py`` holds the compiled loops), ``render_sequence`` animates
a head with a FAP stream and writes PNG frames, an animated GIF or an MP4 with the speech audio.
"""
from .views import VIEWS


def __getattr__(name):
    # The renderer loads the compiled loops, the sequence renderer also the head model: each on
    # first use.
    if name == "Renderer":
        from .renderer import Renderer
        return Renderer
    if name == "render_sequence":
        from .sequence import render_sequence
        return render_sequence
    raise AttributeError(f"module 'fapkit.render' has no attribute {name!r}")


__all__ = ["Renderer", "VIEWS", "render_sequence"]
