"""Subcommands of the ``morphlib`` command line beyond ``validate`` and ``info``."""

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io.faults import check_writable, step, writing
from morphlib.io.meshfiles import MESH_SUFFIXES, WRITE_SUFFIXES, json_default


def int_at_least(low):
    """An argparse type: a whole number >= ``low`` (ASCII digits)."""
    def parse(text):
        if not re.fullmatch(r"[+-]?[0-9]+", str(text).strip()) or int(text) < low:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {text!r}")
        return int(text)

    parse.__name__ = f"integer >= {low}"
    return parse


def add_subcommands(sub):
    """Register ``morph`` on the argparse sub-parser collection ``sub``."""
    from morphlib import defaults
    from morphlib.online.placement import PLACEMENTS
    from morphlib.online.result import METHODS
    from morphlib.online.variants import PATH_VARIANTS

    p = sub.add_parser(
        "morph", help="morph a source into a target guided by a database",
        description="Morph SOURCE into TARGET. Both are model indices or names of the database, or "
                    "mesh files (OBJ/OFF/PLY) outside it, which are remeshed to the database "
                    "connectivity and handled by deformation transfer (Sec. 3.5).")
    p.add_argument("--database", help="folder of meshes, .npz, or procedural:NAME (needed unless --spaces)")
    p.add_argument("--spaces", help="prepared shape spaces (morphlib prepare): no offline stage on this call; "
                                    "with --database, it must be the database they were prepared from")
    p.add_argument("--source", required=True, help="model index or name, or a mesh file")
    p.add_argument("--target", required=True, help="model index or name, or a mesh file")
    p.add_argument("--frames", type=int_at_least(2), default=defaults.N_FRAMES,
                   help=f"frames in all, end points included (default {defaults.N_FRAMES})")
    p.add_argument("--out", required=True, help="output folder (frames.npz, one mesh per frame, summary.json)")
    p.add_argument("--method", choices=METHODS, default="datadriven", help="default: datadriven")
    p.add_argument("--placement", choices=PLACEMENTS, default="keyframes",
                   help="keyframes (default): the first frame is the source and the last the target, each "
                        "where it was given (position, orientation, and scale for mesh files), the motion "
                        "between them interpolated along the morph; source: every frame in the source's "
                        "placement (the target's own motion removed)")
    p.add_argument("--exclude", default=None, help="models to leave out of the database, e.g. 3,5-9")
    p.add_argument("--format", choices=[s[1:] for s in WRITE_SUFFIXES] + ["glb"], default="obj",
                   help="format of the per-frame meshes (default obj); glb: one animated glTF 2.0 binary, "
                        "morph.glb, with a morph target per frame instead")
    p.add_argument("--landmarks", help="JSON or CSV landmark pairs (database template index, input mesh index) "
                                       "for meshes outside the database")
    p.add_argument("--target-landmarks", help="landmarks for the target mesh when its connectivity differs "
                                              "from the source mesh's (default: --landmarks)")
    p.add_argument("--max-size", type=int_at_least(0), default=None,
                   help=f"upsample databases smaller than this (default {defaults.UPSAMPLE_MAX_SIZE})")
    p.add_argument("--path-variant", choices=sorted(PATH_VARIANTS), default=None,
                   help="paper: Sec. 3.2-3.3 as published; discrete: original models only; neighbourhood: small "
                        "spaces of near models; chain: original models, long jumps penalised "
                        f"(default {defaults.PATH_VARIANT}, or the variant --spaces were prepared for)")
    p.add_argument("--iterations", type=int_at_least(1), default=None,
                   help="most interpolation iterations per frame (default: the path variant's)")
    p.add_argument("--time-spacing", choices=["uniform", "distance"], default=None,
                   help="reference times: uniform (paper) or by distance along the path (default: the variant's)")
    p.add_argument("--path-solver", choices=["fast", "cvxpy"], default=defaults.PATH_SOLVER)
    p.add_argument("--seed", type=int_at_least(0), default=None, help=f"default {defaults.SEED}")
    p.add_argument("--quiet", action="store_true",
                   help="no progress output (progress bars are drawn only when stderr is a terminal)")
    p.set_defaults(handler=cmd_morph)

    p = sub.add_parser(
        "prepare", help="prepare a database's shape spaces once, for many morphs",
        description="Align DATABASE and build the shape spaces of a path variant (upsampling and clustering "
                    "for the paper's variant), and write them to one file for morphlib morph --spaces.")
    p.add_argument("--database", required=True, help="folder of meshes, .npz, or procedural:NAME")
    p.add_argument("--out", required=True, help="the prepared-spaces file to write (.npz)")
    p.add_argument("--path-variant", choices=sorted(PATH_VARIANTS), default=defaults.PATH_VARIANT,
                   help=f"default {defaults.PATH_VARIANT}")
    p.add_argument("--exclude", default="", help="models to leave out of the spaces, e.g. 3,5-9")
    p.add_argument("--max-size", type=int_at_least(0), default=defaults.UPSAMPLE_MAX_SIZE,
                   help=f"upsample databases smaller than this (default {defaults.UPSAMPLE_MAX_SIZE})")
    p.add_argument("--seed", type=int_at_least(0), default=defaults.SEED)
    p.add_argument("--cores", type=int_at_least(1), default=None,
                   help="processes for the upsampling (default: every available core)")
    p.add_argument("--scalable", action="store_true", default=None,
                   help="for large databases: float32 models, a sparse graph of near models, no upsampling "
                        "(default above 5000 models)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(handler=cmd_prepare)
    add_landmarks_subcommand(sub)
    return sub


def available_cores():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_output_file(out, suffix=".npz"):
    """A file the tool will write: ``suffix``, not a folder, in a writable (or creatable) folder."""
    out = Path(out)
    if out.suffix.lower() != suffix:
        raise MorphlibError(f"{out}: the prepared spaces are written as {suffix} (name the file *{suffix})")
    if out.is_dir():
        raise MorphlibError(f"{out}: is a folder; give a file name")
    check_writable(out)


def cmd_prepare(args):
    from morphlib.io import results
    from morphlib.io.database import load_database
    from morphlib.offline.prepare import prepare

    check_output_file(args.out)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    parse_index_ranges(args.exclude)
    with step("reading the database"):
        database = load_database(args.database)
    exclude = parse_index_list(args.exclude, database.n_models)
    say(f"database {args.database}: {database.n_models} models, {database.n_vertices} vertices")
    with step(f"preparing the {args.path_variant} shape spaces"):
        prepared = prepare(database, variant=args.path_variant, max_size=args.max_size, seed=args.seed,
                           exclude=exclude, workers=args.cores or available_cores(), show_progress=not args.quiet,
                           scalable=args.scalable)
    with step("writing the prepared spaces"):
        results.save_spaces(args.out, prepared)
    meta = prepared.meta
    say(f"wrote {args.out}: variant {args.path_variant}, {meta['models_after_interp']} models in "
        f"{meta['local_spaces']} local spaces ({meta['timings']['total_s']:.1f} s)")
    return 0


def open_spaces(args):
    """``(database, prepared)`` of ``morphlib morph``: the prepared spaces of ``--spaces`` (None
    without it) and the database (``--database``, checked against the spaces, or the spaces' own
    aligned database). Options of the offline stage must agree with the spaces'."""
    from morphlib.io import results
    from morphlib.io.database import load_database
    from morphlib.offline.prepare import content_hash

    if args.spaces is None:
        if args.database is None:
            raise MorphlibError("morph: give --database (or --spaces from morphlib prepare)")
        return load_database(args.database), None
    prepared = results.load_spaces(args.spaces, mmap=True)
    config = prepared.meta["config"]
    for option, value, stored in (("--max-size", args.max_size, config["max_size"]),
                                  ("--seed", args.seed, config["seed"])):
        if value is not None and value != stored:
            raise MorphlibError(f"{args.spaces}: prepared with {option} {stored}, not {value} "
                                f"(run morphlib prepare {option} {value}, or leave it out)")
    if args.exclude is not None:
        wanted = parse_index_list(args.exclude, prepared.aligned.n_models)
        if sorted(set(wanted)) != config["exclude"]:
            raise MorphlibError(f"{args.spaces}: prepared excluding {config['exclude'] or 'no models'}; --exclude "
                                "must match (or be left out)")
    if args.database is None:
        database = prepared.aligned
    else:
        database = load_database(args.database)
        if content_hash(database) != prepared.meta["content_hash"]:
            raise MorphlibError(f"{args.spaces}: prepared from another database than {args.database} (content "
                                "hash differs); run morphlib prepare on it")
    args.max_size, args.seed = config["max_size"], config["seed"]
    args.exclude = ",".join(map(str, config["exclude"]))
    args.path_variant = args.path_variant or prepared.variant
    return database, prepared


def parse_index_ranges(text):
    """``"3,5-9"`` -> [(3, 3), (5, 9)]: non-negative indices, ranges ascending."""
    ranges = []
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        match = re.fullmatch(r"([0-9]+)(?:-([0-9]+))?", part)
        if match is None:
            raise MorphlibError(f"--exclude: cannot read {part!r} (expected indices or ranges like 3,5-9)")
        lo = int(match.group(1))
        hi = int(match.group(2)) if match.group(2) is not None else lo
        if hi < lo:
            raise MorphlibError(f"--exclude: range {part!r} runs backwards (write {hi}-{lo})")
        ranges.append((lo, hi, part))
    return ranges


def parse_index_list(text, n_models):
    """``"3,5-9"`` -> [3, 5, 6, 7, 8, 9]; every index must be one of the ``n_models`` models."""
    out = []
    for lo, hi, part in parse_index_ranges(text):
        if hi >= n_models:
            raise MorphlibError(f"--exclude: {part!r} is beyond the database's models 0-{n_models - 1}")
        out.extend(range(lo, hi + 1))
    return out


def resolve_model(database, text, option):
    """A model of ``database`` given on the command line: a non-negative index (ASCII digits) into
    the database's order, or else a model name."""
    text = str(text)
    if re.fullmatch(r"[0-9]+", text):
        index = int(text)
        if index >= database.n_models:
            raise MorphlibError(f"{database.path}: {option} {text}: no such model (indices 0-{database.n_models - 1})")
        return index
    if re.fullmatch(r"-[0-9]+", text):
        raise MorphlibError(f"{option} {text}: negative index (give 0-{database.n_models - 1} or a model name)")
    matches = np.flatnonzero(database.names.astype(str) == text)
    if not len(matches):
        raise MorphlibError(f"{database.path}: no model named {text!r} ({option})")
    return int(matches[0])


def check_memory(n_frames, n_vertices):
    """Refuse a morph whose frames cannot fit in memory, before computing it."""
    need = 4 * n_frames * n_vertices * 3 * 8  # frames, their copies and writing buffers
    available = available_memory()
    if available is not None and need > 0.8 * available:
        raise MorphlibError(f"--frames {n_frames}: the morph needs about {need / 2**30:.1f} GiB of memory, "
                            f"{available / 2**30:.1f} GiB are available; use fewer frames")


def available_memory():
    """Bytes of memory available (Linux ``MemAvailable``), or None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def is_mesh_file(text):
    return Path(text).suffix.lower() in MESH_SUFFIXES


def cmd_morph(args):
    from morphlib import defaults
    from morphlib.foreign.morph import morph_foreign
    from morphlib.online.morph import morph

    out = Path(args.out)
    check_output_folder(out)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    parse_index_ranges(args.exclude or "")
    with step("reading the database"):
        database, prepared = open_spaces(args)
    args.exclude = args.exclude or ""
    args.max_size = defaults.UPSAMPLE_MAX_SIZE if args.max_size is None else args.max_size
    args.seed = defaults.SEED if args.seed is None else args.seed
    args.path_variant = args.path_variant or defaults.PATH_VARIANT
    check_memory(args.frames, database.n_vertices)
    exclude = parse_index_list(args.exclude, database.n_models)
    source = args.source if is_mesh_file(args.source) else resolve_model(database, args.source, "--source")
    target = args.target if is_mesh_file(args.target) else resolve_model(database, args.target, "--target")
    say(f"database {args.spaces or args.database}: {database.n_models} models, {database.n_vertices} vertices" +
        (f" (prepared spaces, variant {prepared.variant})" if prepared is not None else ""))
    interpolation = {k: v for k, v in (("iterations", args.iterations), ("time_spacing", args.time_spacing))
                     if v is not None}
    options = dict(n_frames=args.frames, method=args.method, max_size=args.max_size, seed=args.seed,
                   path_options={"solver": args.path_solver}, interpolation=interpolation,
                   show_progress=not args.quiet, variant=args.path_variant, placement=args.placement)
    with step(f"morphing ({args.method}, {args.frames} frames of {database.n_vertices} vertices)"):
        if is_mesh_file(args.source) or is_mesh_file(args.target):
            result, summary_extra = morph_foreign(database, source, target, landmarks=args.landmarks,
                                                  target_landmarks=args.target_landmarks, exclude=exclude, say=say,
                                                  prepared=prepared, **options)
            faces = summary_extra.pop("faces")
        else:
            result, space_db = morph(database, source, target, exclude=exclude, prepared=prepared, **options)
            faces = database.faces
            summary_extra = {"source": database.names[source].item(), "target": database.names[target].item()}
            if space_db is not None:
                summary_extra.update(models=database.n_models, models_after_interp=space_db.n_models,
                                     local_spaces=int(len(space_db.exemplars)))
    summary = {"database": str(args.database or prepared.meta.get("database")),
               **({"spaces": str(args.spaces)} if args.spaces else {}), "path_variant": args.path_variant,
               "placement": args.placement, **summary_extra,
               **result.summary(space_db if not is_mesh_file(args.source) and not is_mesh_file(args.target) else None)}
    with step("writing the frames"):
        write_morph_folder(out, result.frames, faces, summary, fmt=args.format)
    say(f"wrote {len(result.frames)} frames to {out}/ ({args.method}; " +
        ", ".join(f"{k} {v:.3f}" for k, v in result.timings.items()) + ")")
    return 0


#: the files ``morphlib morph`` writes into its output folder
OUTPUT_FILE = re.compile(r"^(frames\.npz|summary\.json|morph\.glb|frame_\d{3,}\.(obj|ply|off))$")


def check_output_folder(out):
    """An output folder may be new, empty, or an earlier morph output holding only the files the
    tool writes (which are then replaced); its parent must be writable. Checked before any work."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise MorphlibError(f"{out}: exists and is not a folder")
    if out.is_dir():
        entries = sorted(p.name for p in out.iterdir())
        if entries and "summary.json" not in entries:
            raise MorphlibError(f"{out}: folder exists and is not an earlier morph output (no summary.json); "
                                "choose another --out")
        foreign = [name for name in entries if not OUTPUT_FILE.match(name)]
        if foreign:
            raise MorphlibError(f"{out}: holds files morphlib did not write ({', '.join(foreign[:3])}"
                                f"{', ...' if len(foreign) > 3 else ''}); choose another --out")
    check_writable(out)


def write_morph_folder(out, frames, faces, summary, fmt="obj"):
    """Write ``frames.npz``, ``frame_XXX.<fmt>`` (or, for ``fmt="glb"``, one animated ``morph.glb``:
    :func:`morphlib.output.gltf.write_morph_glb`) and ``summary.json`` into ``out``.

    Everything is written to a temporary sibling folder first. A new ``out`` is that folder
    renamed; an earlier morph output gets the new files moved in one by one and loses only its
    own stale ``frame_*`` files: nothing the tool did not write is ever deleted."""
    from morphlib.io.meshfiles import write_mesh_sequence

    out = Path(out)
    check_output_folder(out)
    parent = out.resolve().parent
    created = [p for p in [parent, *parent.parents] if not p.exists()]  # removed again on failure
    done = False
    try:
        with writing(out):
            parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.resolve().name}.", dir=parent))
    except BaseException:
        _remove_empty(created)
        raise
    try:
        with writing(out / "frames.npz"):
            np.savez(tmp / "frames.npz", vertices=frames, faces=faces)  # float64 coordinates barely compress
        try:
            if fmt == "glb":
                from morphlib.output.gltf import write_morph_glb

                write_morph_glb(tmp / "morph.glb", frames, faces)
            if fmt != "glb":
                write_mesh_sequence([tmp / f"frame_{k:03d}.{fmt}" for k in range(len(frames))], frames, faces)
        except MorphlibError as exc:  # name the file the user asked for, not its hidden first home
            raise type(exc)(str(exc).replace(str(tmp), str(out))) from None
        except BaseException as exc:
            if getattr(exc, "morphlib_path", None) is not None:
                exc.morphlib_path = Path(str(exc.morphlib_path).replace(str(tmp), str(out)))
            raise
        with writing(out / "summary.json"):
            (tmp / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
        if not out.exists():
            try:
                tmp.rename(out)
                done = True
                return out
            except OSError:
                # another morph created `out` meanwhile: treat it as an earlier output
                if not out.is_dir():
                    raise MorphlibError(f"{out}: could not be created") from None
                check_output_folder(out)
        new = {p.name for p in tmp.iterdir()}
        for name in sorted(new - {"summary.json"}) + ["summary.json"]:
            with writing(out / name):
                os.replace(tmp / name, out / name)
        for stale in out.iterdir():
            if stale.name not in new and OUTPUT_FILE.match(stale.name):
                stale.unlink()
        done = True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if not done:
            _remove_empty(created)
    return out


def _remove_empty(folders):
    """Remove ``folders`` (innermost first) while they are empty: what a failed write created."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


def add_landmarks_subcommand(sub):
    """Register ``landmarks`` (the landmark picking page, :mod:`morphlib.output.picker`) on ``sub``."""
    from morphlib import defaults

    p = sub.add_parser(
        "landmarks", help="write a page for picking the landmarks of a mesh outside the database",
        description="Write one self-contained HTML page showing a database template and an input mesh side "
                    "by side, on which landmark pairs are clicked, checked (similarity-fit residuals) and "
                    "downloaded as the JSON that morphlib morph --landmarks reads.")
    p.add_argument("--database", required=True, help="folder of meshes, .npz, or procedural:NAME")
    p.add_argument("--input", required=True, help="the mesh outside the database (OBJ/OFF/PLY/STL)")
    p.add_argument("--template", default=str(defaults.ALIGN_REFERENCE),
                   help=f"database model shown as the template, index or name (default {defaults.ALIGN_REFERENCE}, "
                        "the alignment reference; every model has the same vertex indices)")
    p.add_argument("--landmarks", help="JSON or CSV landmark pairs to preload (template index, input index)")
    p.add_argument("--suggest", action="store_true",
                   help="preload suggested pairs to confirm: the template fitted onto the input (best database "
                        "pose, affine), each template vertex paired with the nearest input vertex; with --landmarks, "
                        "new input vertices for its template vertices (e.g. a file made for another input)")
    p.add_argument("--suggest-count", type=int, default=16,
                   help="pairs suggested without --landmarks: template vertices spread by farthest-point "
                        "sampling, extremities first (default 16)")
    p.add_argument("--out", required=True, help="the page to write (.html)")
    p.add_argument("--up", choices=["x", "y", "z"], default="y", help="up axis of the initial views (default y)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(handler=cmd_landmarks)


def cmd_landmarks(args):
    from morphlib.foreign.landmarks import read_landmarks
    from morphlib.io.database import load_database
    from morphlib.io.meshfiles import read_mesh
    from morphlib.output.picker import write_picker

    out = Path(args.out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise MorphlibError(f"{out}: the picking page is written as .html (name the file *.html)")
    if out.is_dir():
        raise MorphlibError(f"{out}: is a folder; give a file name")
    check_writable(out)
    if args.suggest and args.suggest_count < 1:
        raise MorphlibError(f"--suggest-count must be at least 1, not {args.suggest_count}")
    with step("reading the database"):
        database = load_database(args.database)
    template = resolve_model(database, args.template, "--template")
    V, F = read_mesh(args.input)
    pairs, names = None, None
    if args.landmarks:
        from morphlib.errors import LandmarkError

        try:
            pairs, names = read_landmarks(args.landmarks, database.n_vertices, len(V), return_names=True)
        except LandmarkError as error:
            raise LandmarkError(f"{error} (columns: database template vertex, vertex of the input {args.input})") \
                from None
    suggested = ""
    if args.suggest:
        from morphlib.foreign.suggest import farthest_point_vertices, suggest_landmarks

        with step("suggesting landmark pairs"):
            vertices = (pairs[:, 0] if pairs is not None
                        else farthest_point_vertices(database.vertices[template], args.suggest_count))
            pairs, _, fit = suggest_landmarks(database.vertices, database.faces, V, F, vertices)
        names = names if names is not None else [f"suggested_{k + 1}" for k in range(len(pairs))]
        suggested = (f", {len(pairs)} suggested pairs (fitted from model {database.names[fit.pose]}: two-way mean "
                     f"distance {fit.distance:.4f} of the input's diagonal; confirm or move them)")
    with writing(out):
        write_picker(out, database.vertices[template], database.faces, V, F, pairs=pairs, names=names,
                     template_name=str(database.names[template]), input_name=Path(args.input).name,
                     database=str(args.database), up=args.up)
    if not args.quiet:
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): template {database.names[template]} "
              f"({database.n_vertices} vertices), input {args.input} ({len(V)} vertices)"
              + (suggested or (f", {len(pairs)} pairs from {args.landmarks}" if pairs is not None else "")),
              file=sys.stderr)
    return 0
