"""Shared helpers of the workflow stages: logging and the script wrapper (files: :mod:`morphlib.io.results`)."""

import sys
from pathlib import Path


def log(message):
    """Progress line on standard error (redirected to the rule's log by the scripts)."""
    print(message, file=sys.stderr, flush=True)


class logged:
    """Context manager for Snakemake scripts: stderr (and stdout) go to the rule's log, and a
    :class:`~morphlib.errors.MorphlibError` ends the script with its one-line message (also
    printed to the console's stderr) and exit status 2 (the error contract of the CLI); so does a
    MemoryError (:func:`morphlib.io.faults.memory_message`, naming the job's first output). Every
    output is written atomically (:mod:`morphlib.io.results`): a failed job leaves none."""

    def __init__(self, snakemake):
        self.log_path = snakemake.log[0] if len(snakemake.log) else None
        outputs = getattr(snakemake, "output", [])
        self.output = outputs[0] if len(outputs) else getattr(snakemake, "rule", "job")

    def __enter__(self):
        self.console = sys.__stderr__
        if self.log_path:
            Path(self.log_path).parent.mkdir(parents=True, exist_ok=True)
            self.handle = open(self.log_path, "w", buffering=1)
            sys.stderr = sys.stdout = self.handle
        return self

    def __exit__(self, exc_type, exc, tb):
        from morphlib.errors import MorphlibError

        if self.log_path:
            sys.stderr, sys.stdout = sys.__stderr__, sys.__stdout__
            try:
                self.handle.close()
            except OSError:  # the disk that failed the job may refuse the log too
                pass
        if exc_type is not None and issubclass(exc_type, MemoryError):
            from morphlib.io.faults import out_of_memory

            exc_type, exc = MorphlibError, out_of_memory(self.output, exc)
        if exc_type is not None and issubclass(exc_type, MorphlibError):
            message = f"morphlib: error: {exc}"
            print(message, file=self.console)
            if self.log_path:
                try:
                    with open(self.log_path, "a") as handle:
                        handle.write(message + "\n")
                except OSError:  # a full disk: the console has the line
                    pass
            raise SystemExit(2)
        if exc_type is not None and self.log_path:
            import traceback

            with open(self.log_path, "a") as handle:
                traceback.print_exception(exc_type, exc, tb, file=handle)
        return False
