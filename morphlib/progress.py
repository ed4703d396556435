"""Progress bars on standard error for long steps (tqdm, with an ETA).

A bar is drawn only when the stream is a terminal: in workflow logs, pipes and redirected output
nothing is printed (the stages log their own lines), and ``--quiet`` turns progress off where it
is called (``show_progress=False``).
"""

import sys


def progress(iterable, desc="", total=None, stream=None, min_interval=0.5):
    """Yield from ``iterable`` while a tqdm bar (count, rate, ETA) runs on a terminal stream.

    Parameters
    ----------
    iterable : iterable
    desc : str
        Label printed before the bar.
    total : int, optional
        Number of items; taken from ``len(iterable)`` when available (the ETA needs it).
    stream : file, optional
        Defaults to ``sys.stderr``. When ``stream.isatty()`` is false nothing is printed.
    min_interval : float
        Least seconds between two redraws of the bar.

    Yields
    ------
    the items of ``iterable``, unchanged.
    """
    stream = stream or sys.stderr
    isatty = getattr(stream, "isatty", None)
    if not (callable(isatty) and isatty()):
        yield from iterable
        return
    if total is None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    from tqdm import tqdm

    with tqdm(iterable, desc=desc or None, total=total, file=stream, mininterval=min_interval,
              dynamic_ncols=True, leave=True) as bar:
        yield from bar


def say(message, stream=None):
    """One line of progress on standard error (or ``stream``), flushed at once."""
    print(message, file=stream or sys.stderr, flush=True)
