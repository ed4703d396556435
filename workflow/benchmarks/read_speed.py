"""Mesh reading speed: ``read_mesh`` (trimesh for OBJ/OFF) against the project's own parser.

Writes the frames of a sequence (default: the samba sequence, 175 OBJ files of 9971 vertices) to a
temporary folder, then reads them all with ``read_mesh(path)``, with trimesh alone
(``io_library.library_read``, its guards included) and with ``read_mesh(path, strict=True)`` (the
hand-written reader the project used before), several repeats in one run, alternating. Prints a
table and writes ``results/benchmarks/read_speed.csv`` (``--out``).

    python workflow/benchmarks/read_speed.py [/path/to/dataset.npz] [--format obj] [--repeats 5]
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from morphlib.io.library import library_read
from morphlib.io.meshfiles import read_mesh, write_mesh

DEFAULT = Path(__file__).resolve().parents[3] / "shared/datasets/vlasic_samba/vlasic_samba.npz"


READERS = {
    "read_mesh": lambda path: read_mesh(path),                       # what the project uses now
    "trimesh (guarded)": lambda path: library_read(path, path.suffix),  # the library alone, with guards
    "strict (old)": lambda path: read_mesh(path, strict=True),      # the hand-written reader
}


def time_reads(paths, reader):
    """Seconds to read every file of ``paths`` once with ``READERS[reader]``."""
    read = READERS[reader]
    start = time.perf_counter()
    for path in paths:
        read(path)
    return time.perf_counter() - start


def benchmark(vertices, faces, fmt="obj", repeats=5, dataset=""):
    """Median seconds of reading all frames with both readers.

    Parameters
    ----------
    vertices : (N, n, 3) float64
    faces : (m, 3) int64
    fmt : str
        ``obj``, ``off`` or ``ply``.
    repeats : int

    Returns
    -------
    list of dict
        One row per reader: ``reader``, ``files``, ``median_s``, ``min_s``, ``per_file_ms``,
        ``ratio_to_read_mesh`` (reader / ``read_mesh``).
    """
    with tempfile.TemporaryDirectory() as tmp:
        paths = [write_mesh(Path(tmp) / f"frame{k:04d}.{fmt}", V, faces) for k, V in enumerate(vertices)]
        for path in paths[:3]:  # same arrays from every reader
            a, b = read_mesh(path), read_mesh(path, strict=True)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), path
            c = library_read(path, path.suffix)
            assert c is not None and np.array_equal(a[0], c[0]) and np.array_equal(a[1], c[1]), path
        times = {name: [] for name in READERS}
        for name in READERS:
            time_reads(paths[:5], name)  # warm up imports and caches
        for _ in range(repeats):  # alternating, so that load on the machine hits every reader alike
            for name in READERS:
                times[name].append(time_reads(paths, name))
    new = statistics.median(times["read_mesh"])
    return [{"dataset": dataset, "format": fmt, "reader": name, "files": len(vertices),
             "vertices": vertices.shape[1], "repeats": repeats, "median_s": statistics.median(t),
             "min_s": min(t), "per_file_ms": 1e3 * statistics.median(t) / len(vertices),
             "ratio_to_read_mesh": statistics.median(t) / new} for name, t in times.items()]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database", nargs="?", default=str(DEFAULT))
    parser.add_argument("--format", default="obj", choices=["obj", "off", "ply"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default="results/benchmarks/read_speed.csv")
    args = parser.parse_args(argv)
    import pandas as pd

    with np.load(args.database) as data:
        vertices, faces = np.asarray(data["vertices"], dtype=np.float64), np.asarray(data["faces"])
    rows = benchmark(vertices, faces, args.format, args.repeats, Path(args.database).stem)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(out, index=False)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
