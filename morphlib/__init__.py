"""morphlib: data-driven shape morphing (Gao, Lai, Huang, Hu, Eurographics 2013).

The public API, importable from here::

    import morphlib
    database = morphlib.load_database("procedural:default")
    result, _ = morphlib.morph(database, 17, 29)          # two database models
    spaces = morphlib.prepare(database)                    # the offline stage, once
    result, summary = morphlib.morph_foreign(database, "cat.obj", 29, landmarks="cat.json")

Subpackages, in the order of the data flow: :mod:`~morphlib.io` (files, databases, artifacts),
:mod:`~morphlib.geometry` and :mod:`~morphlib.solvers` (primitives), :mod:`~morphlib.offline`
(Sec. 3.1-3.2), :mod:`~morphlib.online` (Sec. 3.3-3.4), :mod:`~morphlib.foreign` (Sec. 3.5),
:mod:`~morphlib.evaluation` (metrics, protocols, baselines), :mod:`~morphlib.output` (figures,
pages, glTF) and :mod:`~morphlib.stages` (the workflow's steps).
"""

__version__ = "0.1.0"

from morphlib.errors import DatabaseError, MeshFormatError, MorphlibError  # noqa: F401

#: public names and their modules, imported on first use (``import morphlib`` stays light)
_PUBLIC = {
    "load_database": "morphlib.io.database",
    "MeshDatabase": "morphlib.io.database",
    "prepare": "morphlib.offline.prepare",
    "PreparedSpaces": "morphlib.offline.prepare",
    "morph": "morphlib.online.morph",
    "MorphResult": "morphlib.online.result",
    "morph_foreign": "morphlib.foreign.morph",
    "save_spaces": "morphlib.io.results",
    "load_spaces": "morphlib.io.results",
}

__all__ = ["DatabaseError", "MeshFormatError", "MorphlibError", *_PUBLIC]


def __getattr__(name):
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'morphlib' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
