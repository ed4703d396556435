"""The ``morphlib`` command line.

Every error is reported as one line ``morphlib: error: <file>: <problem>`` with exit status 2.
"""

import argparse
import json
import signal
import sys
import warnings

import numpy as np

from morphlib.errors import MorphlibError


class OneLineParser(argparse.ArgumentParser):
    """argparse with the project's error contract: one line ``morphlib: error: ...``, status 2."""

    def error(self, message):
        print(f"morphlib: error: {self.prog.split()[-1] if ' ' in self.prog else self.prog}: {message}",
              file=sys.stderr)
        raise SystemExit(2)


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    warnings.showwarning = _one_line_warning
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.handler(args) or 0
    except MorphlibError as exc:
        print(f"morphlib: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:
        from morphlib.io.faults import memory_message

        print(f"morphlib: error: {memory_message(getattr(args, 'out', None) or args.command, exc)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        # the conventional 128 + signal status; a write it cut short left nothing and is named
        word, status = ("interrupted", 130) if isinstance(exc, KeyboardInterrupt) else ("terminated", 143)
        path = getattr(exc, "morphlib_path", None)
        print(f"morphlib: error: {path}: {word} while writing; nothing was left behind, run the command again"
              if path is not None else f"morphlib: {word}", file=sys.stderr)
        return status
    finally:
        signal.signal(signal.SIGTERM, previous)


def build_parser():
    parser = OneLineParser(
        prog="morphlib",
        description="Data-driven shape morphing (Gao, Lai, Huang, Hu, Eurographics 2013).",
    )
    from morphlib import __version__

    parser.add_argument("--version", action="version", version=f"morphlib {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("validate", help="check a mesh database (folder, .npz or procedural:NAME)",
                       description="Check a mesh database and report every problem found.")
    p.add_argument("path", help="folder of OBJ/OFF/PLY meshes, an .npz, or procedural:NAME")
    p.set_defaults(handler=cmd_validate)

    p = sub.add_parser("info", help="print a summary of a mesh database",
                       description="Print the size, bounding box and extra arrays of a database.")
    p.add_argument("path")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(handler=cmd_info)

    from morphlib import commands

    commands.add_subcommands(sub)
    return parser


def cmd_validate(args):
    from morphlib.io.database import load_database
    from morphlib.io.validate import check_database

    database = load_database(args.path, validate=False)
    report = check_database(database.vertices, database.faces, database.names, args.path)
    for warning in report.warnings:
        print(f"{args.path}: warning: {warning}")
    if report.problems:
        for problem in report.problems:
            print(f"{args.path}: {problem}", file=sys.stderr)
        print(f"{args.path}: INVALID ({len(report.problems)} problems)", file=sys.stderr)
        return 1
    print(f"{args.path}: valid ({database.n_models} models, {database.n_vertices} vertices, "
          f"{len(database.faces)} faces)")
    return 0


def cmd_info(args):
    from morphlib.io.database import load_database

    database = load_database(args.path)
    V = database.vertices
    lo, hi = V.min(axis=(0, 1)), V.max(axis=(0, 1))
    info = {
        "path": str(args.path),
        "models": database.n_models,
        "vertices": database.n_vertices,
        "faces": int(len(database.faces)),
        "bbox_min": lo.round(6).tolist(),
        "bbox_max": hi.round(6).tolist(),
        "bbox_diagonal": float(np.linalg.norm(hi - lo)),
        "names": database.names[:5].tolist() + (["..."] if database.n_models > 5 else []),
        "extras": {key: list(np.shape(value)) for key, value in database.extras.items()},
        "experiments": len(database.experiments()),
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for key, value in info.items():
            print(f"{key:14s} {value}")
    return 0


class Terminated(BaseException):
    """SIGTERM, raised where the command is, so that its clean-up (temporary output) runs."""


def _terminate(signum, frame):
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"morphlib: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
