"""Exception types. Every message is one line naming the file (if any) and the problem."""


class MorphlibError(Exception):
    """Base class for errors that the command line reports as one line and exit status 2."""


class MeshFormatError(MorphlibError):
    """A mesh file cannot be read or written."""


class DatabaseError(MorphlibError):
    """A mesh database is malformed (inconsistent connectivity, bad values, ...)."""


def located(path, message):
    """Return ``"<path>: <message>"``, or the message alone when ``path`` is None."""
    return f"{path}: {message}" if path is not None else str(message)
