"""Subcommands of the ``morphlib`` command line beyond ``validate`` and ``info``."""

import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io import MESH_SUFFIXES, json_default


def add_subcommands(sub):
    """Register ``morph`` on the argparse sub-parser collection ``sub``."""
    from morphlib import defaults
    from morphlib.pipeline import METHODS, PATH_VARIANTS

    p = sub.add_parser(
        "morph", help="morph a source into a target guided by a database",
        description="Morph SOURCE into TARGET. Both are model indices or names of the database, or "
                    "mesh files (OBJ/OFF/PLY) outside it, which are remeshed to the database "
                    "connectivity and handled by deformation transfer (Sec. 3.5).")
    p.add_argument("--database", required=True, help="folder of meshes, .npz, or procedural:NAME")
    p.add_argument("--source", required=True, help="model index or name, or a mesh file")
    p.add_argument("--target", required=True, help="model index or name, or a mesh file")
    p.add_argument("--frames", type=int, default=defaults.N_FRAMES,
                   help=f"frames in all, end points included (default {defaults.N_FRAMES})")
    p.add_argument("--out", required=True, help="output folder (frames.npz, one mesh per frame, summary.json)")
    p.add_argument("--method", choices=METHODS, default="datadriven", help="default: datadriven")
    p.add_argument("--exclude", default="", help="models to leave out of the database, e.g. 3,5-9")
    p.add_argument("--format", choices=[s[1:] for s in MESH_SUFFIXES], default="obj",
                   help="format of the per-frame meshes (default obj)")
    p.add_argument("--landmarks", help="JSON or CSV landmark pairs (database template index, input mesh index) "
                                       "for meshes outside the database")
    p.add_argument("--target-landmarks", help="landmarks for the target mesh when its connectivity differs "
                                              "from the source mesh's (default: --landmarks)")
    p.add_argument("--max-size", type=int, default=defaults.UPSAMPLE_MAX_SIZE,
                   help=f"upsample databases smaller than this (default {defaults.UPSAMPLE_MAX_SIZE})")
    p.add_argument("--path-variant", choices=sorted(PATH_VARIANTS), default=defaults.PATH_VARIANT,
                   help="paper: Sec. 3.2-3.3 as published; discrete: original models only; neighbourhood: small "
                        "spaces of near models; chain: original models, long jumps penalised "
                        f"(default {defaults.PATH_VARIANT})")
    p.add_argument("--iterations", type=int, default=None,
                   help="most interpolation iterations per frame (default: the path variant's)")
    p.add_argument("--time-spacing", choices=["uniform", "distance"], default=None,
                   help="reference times: uniform (paper) or by distance along the path (default: the variant's)")
    p.add_argument("--path-solver", choices=["fast", "cvxpy"], default=defaults.PATH_SOLVER)
    p.add_argument("--seed", type=int, default=defaults.SEED)
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(handler=cmd_morph)
    return sub


def parse_index_list(text):
    """``"3,5-9"`` -> [3, 5, 6, 7, 8, 9]."""
    out = []
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        try:
            if "-" in part[1:]:
                lo, hi = part.split("-", 1)
                out.extend(range(int(lo), int(hi) + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise MorphlibError(f"--exclude: cannot read {part!r} (expected indices or ranges like 3,5-9)") from None
    return out


def is_mesh_file(text):
    return Path(text).suffix.lower() in MESH_SUFFIXES


def cmd_morph(args):
    from morphlib.database import load_database
    from morphlib.pipeline import morph, morph_foreign

    if args.frames < 2:
        raise MorphlibError(f"--frames must be at least 2, got {args.frames}")
    out = Path(args.out)
    check_output_folder(out)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    database = load_database(args.database)
    say(f"database {args.database}: {database.n_models} models, {database.n_vertices} vertices")
    interpolation = {k: v for k, v in (("iterations", args.iterations), ("time_spacing", args.time_spacing))
                     if v is not None}
    options = dict(n_frames=args.frames, method=args.method, max_size=args.max_size, seed=args.seed,
                   path_options={"solver": args.path_solver}, interpolation=interpolation,
                   show_progress=not args.quiet, variant=args.path_variant)
    if is_mesh_file(args.source) or is_mesh_file(args.target):
        result, summary_extra = morph_foreign(database, args.source, args.target, landmarks=args.landmarks,
                                              target_landmarks=args.target_landmarks, exclude=parse_index_list(args.exclude), say=say, **options)
        faces = summary_extra.pop("faces")
    else:
        result, space_db = morph(database, args.source, args.target, exclude=parse_index_list(args.exclude),
                                 **options)
        faces = database.faces
        summary_extra = {"source": database.names[database.index(args.source)].item(),
                         "target": database.names[database.index(args.target)].item()}
        if space_db is not None:
            summary_extra.update(models=database.n_models, models_after_interp=space_db.n_models,
                                 local_spaces=int(len(space_db.exemplars)))
    summary = {"database": str(args.database), "path_variant": args.path_variant, **summary_extra,
               **result.summary(space_db if not is_mesh_file(args.source) and not is_mesh_file(args.target) else None)}
    write_morph_folder(out, result.frames, faces, summary, fmt=args.format)
    say(f"wrote {len(result.frames)} frames to {out}/ ({args.method}; " +
        ", ".join(f"{k} {v:.3f}" for k, v in result.timings.items()) + ")")
    return 0


def check_output_folder(out):
    """An output folder may be new, empty, or an earlier morph output (it is then replaced)."""
    if out.exists() and not out.is_dir():
        raise MorphlibError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "summary.json").is_file():
        raise MorphlibError(f"{out}: folder exists and is not an earlier morph output (no summary.json); "
                            "choose another --out")


def write_morph_folder(out, frames, faces, summary, fmt="obj"):
    """Write ``frames.npz``, ``frame_XXX.<fmt>`` and ``summary.json`` into ``out`` all at once:
    everything goes to a temporary sibling folder first, which replaces ``out`` at the end."""
    from morphlib.io import write_mesh

    out = Path(out)
    check_output_folder(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        np.savez_compressed(tmp / "frames.npz", vertices=frames, faces=faces)
        for k, V in enumerate(frames):
            write_mesh(tmp / f"frame_{k:03d}.{fmt}", V, faces)
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


