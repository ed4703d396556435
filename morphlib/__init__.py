"""morphlib: data-driven shape morphing (Gao, Lai, Huang, Hu, Eurographics 2013)."""

__version__ = "0.1.0"

from morphlib.errors import DatabaseError, MeshFormatError, MorphlibError  # noqa: F401
