"""Exception types. Every message is one line naming the file (if any) and the problem."""


class MorphlibError(Exception):
    """Base class for errors that the command line reports as one line and exit status 2."""


class MeshFormatError(MorphlibError):
    """A mesh file cannot be read or written."""


class DatabaseError(MorphlibError):
    """A mesh database is malformed (inconsistent connectivity, bad values, ...)."""


class LandmarkError(MorphlibError):
    """A landmark set does not fit the meshes or its file cannot be read."""


class RemeshError(MorphlibError):
    """Correspondence remeshing failed."""


class MeshTopologyError(RemeshError):
    """An input mesh is not a single closed (watertight, edge-manifold) component."""


class RegistrationError(RemeshError):
    """The non-rigid registration did not converge to the target surface."""


class TransferError(MorphlibError):
    """Deformation transfer or closest-model fitting got inconsistent input."""


def located(path, message):
    """Return ``"<path>: <message>"``, or the message alone when ``path`` is None."""
    return f"{path}: {message}" if path is not None else str(message)


class StorageError(MorphlibError):
    """The machine failed a file operation (full disk, permissions, read-only or special filesystem)."""


class DamagedFileError(MorphlibError):
    """A file the tool wrote earlier is damaged or truncated (checksum, archive or header)."""


class OutOfMemoryError(MorphlibError):
    """A step needed more memory than the machine (or the process's limit) gives."""
