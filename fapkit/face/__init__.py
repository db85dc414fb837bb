"""Head models: mesh, MPEG-4 feature points, FAPU and FAP deformation (paper section 2).

``generic_head()`` is fapkit's own procedurally built head; ``load_head(path, fdp)`` brings any
mesh with its feature points; ``export_head(head, path)`` writes one out.
"""
from .model import HeadModel
from .generic import generic_head, make_generic_head
from .loaders import load_head, read_wfm
from .export import export_head

__all__ = ["HeadModel", "generic_head", "make_generic_head", "load_head", "read_wfm", "export_head"]
