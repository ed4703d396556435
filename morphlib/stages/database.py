"""Database stages: generation, reading and validation, alignment, distances, Figure 1."""

import numpy as np

from morphlib.io import results
from morphlib.stages.common import log


def generate_database(output, character="default", seed=0, n_models=80, n_heldout=200):
    """Write the procedural database of ``character`` to ``output`` (.npz)."""
    from morphlib.procedural import generate_database as generate, save_database_npz

    log(f"generating procedural database {character!r} (seed {seed}, {n_models} models, {n_heldout} held out)")
    data = generate(seed=seed, n_models=n_models, n_heldout=n_heldout, character=character)
    save_database_npz(output, data)
    log(f"wrote {output}: {data['vertices'].shape[0]} models x {data['vertices'].shape[1]} vertices")


def build_database(source, output):
    """Read and validate a database (folder, .npz, procedural:NAME); write it as float64 .npz."""
    from morphlib.io.database import load_database

    database = load_database(source)
    log(f"{source}: {database.n_models} models, {database.n_vertices} vertices, {len(database.faces)} faces")
    database.save_npz(output, compressed=False)


def align_database(source, output, reference=0):
    """Rigidly align every model to model ``reference`` (Procrustes, no scale, no reflection)."""
    from morphlib.errors import MorphlibError
    from morphlib.geometry.align import align_database as align, align_to
    from morphlib.io.database import MeshDatabase, load_database

    database = load_database(source)
    if not 0 <= int(reference) < database.n_models:
        raise MorphlibError(f"{source}: config align.reference is {reference}, but the database has "
                            f"{database.n_models} models (0-{database.n_models - 1})")
    aligned, rotations, translations = align(database.vertices, reference=reference)
    residual = np.sqrt(((aligned - aligned[reference]) ** 2).sum(-1).mean(-1))
    log(f"aligned {database.n_models} models to model {reference}; RMS residual "
        f"median {np.median(residual):.4g}, max {residual.max():.4g}")
    extras = dict(database.extras, align_rotations=rotations, align_translations=translations)
    if "heldout_vertices" in extras:
        extras["heldout_vertices"] = align_to(extras["heldout_vertices"], aligned[reference])
    MeshDatabase(aligned, database.faces, database.names, extras, database.path).save_npz(output, compressed=False)


def distance_matrix(source, output):
    """d̄ and d = d̄² of Eq. 1 for all pairs of the aligned database."""
    from morphlib.io.database import load_database
    from morphlib.offline.distance import distance_matrix as distances

    database = load_database(source, validate=False)
    dbar = distances(database.vertices)
    log(f"distance matrix {dbar.shape}: median d̄ {np.median(dbar[np.triu_indices(len(dbar), 1)]):.4g}")
    results.save_distances(output, dbar, database.names)


def plot_rank_fit(inputs, datasets, figure, table, fit_fraction=0.5):
    """Figure 1: rank function of d̄ and its quadratic fit, one curve pair per dataset, plus a TSV."""
    import pandas as pd

    from morphlib.offline.distance import rank_fit

    curves, rows = {}, []
    for name, path in zip(datasets, inputs):
        dbar = results.load_distances(path)
        curves[name] = dbar
        fit = rank_fit(dbar, fit_fraction=fit_fraction)
        rows.append({"dataset": name, "models": len(dbar), **fit, "fit_fraction": fit_fraction})
    from morphlib.output.figures import plot_rank_fit as plot

    plot(curves, figure)
    results.save_table(table, pd.DataFrame(rows))
    log(pd.DataFrame(rows).to_string(index=False))


def plot_database(source, figure):
    """A grid of database poses (procedural database) so a person sees what the data is."""
    from morphlib.procedural import plot_database_grid

    with np.load(source) as data:
        arrays = {key: data[key] for key in data.files}
    plot_database_grid(arrays, figure)
    log(f"wrote {figure}")
