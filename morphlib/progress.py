"""Minimal progress output on standard error for long steps."""

import sys
import time


def progress(iterable, desc="", total=None, stream=None, min_interval=0.5):
    """Yield from ``iterable`` while printing ``desc: i/total`` lines to stderr.

    Parameters
    ----------
    iterable : iterable
    desc : str
        Label printed before the counter.
    total : int, optional
        Number of items; taken from ``len(iterable)`` when available.
    stream : file, optional
        Defaults to ``sys.stderr``.
    min_interval : float
        Seconds between two printed updates (the last item is always printed).
    """
    stream = stream or sys.stderr
    if total is None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    start = last = time.perf_counter()
    count = 0
    for count, item in enumerate(iterable, start=1):
        yield item
        now = time.perf_counter()
        if now - last >= min_interval or (total is not None and count == total):
            last = now
            of = f"/{total}" if total is not None else ""
            print(f"{desc}: {count}{of} ({now - start:.1f} s)", file=stream, flush=True)
