"""Paper figures as PNG files: plots with matplotlib (Agg, no pyplot state), meshes with
:mod:`morphlib.output.render`.

Every function writes its file atomically (temporary file, then ``os.replace``) and returns the
path. Mesh figures share one camera across all the models they show, so sizes and positions are
comparable; ``azimuth``, ``elevation`` and ``up`` choose the view (datasets differ in their up
axis: see the dataset section of the configuration).
"""

import os

import numpy as np

from morphlib.errors import MorphlibError
from morphlib.io.meshfiles import atomic_output
from morphlib.offline.distance import rank_fit, rank_function
from morphlib.output import render

__all__ = [
    "column_indices",
    "plot_cluster",
    "plot_displacement",
    "plot_method_comparison",
    "plot_morph_strip",
    "plot_rank_fit",
    "plot_references",
    "rank_fit",
    "save_morph_gif",
]

BLUE = "#1f5fbf"
GREEN = "#2e9e3e"


def _new_figure(width_in, height_in, dpi):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save_figure(fig, path):
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    return os.fspath(path)


def _stack(frames, name):
    arr = np.asarray(frames, dtype=float)
    if arr.ndim != 3 or arr.shape[-1] != 3 or len(arr) == 0:
        raise MorphlibError(f"figures: {name} must be a non-empty (K, n, 3) stack, got {arr.shape}")
    return arr


def column_indices(n_frames, n_columns=8):
    """At most ``n_columns`` evenly spaced frame indices, always including the first and last."""
    if n_frames <= n_columns:
        return np.arange(n_frames)
    return np.unique(np.rint(np.linspace(0, n_frames - 1, n_columns)).astype(int))


def _time_labels(indices, n_frames):
    return [f"t={i / max(n_frames - 1, 1):.2f}" for i in indices]


def _title_band(img, title, height=26):
    from PIL import Image

    if not title:
        return img
    canvas = Image.new("RGB", (img.shape[1], img.shape[0] + height), (255, 255, 255))
    canvas.paste(Image.fromarray(img), (0, height))
    render._draw_text(canvas, str(title), (0, 0, img.shape[1], height), font_px=height - 8)
    return np.asarray(canvas)


def plot_rank_fit(curves, path, fit_fraction=0.5, columns=4, dpi=100):
    """Figure 1: the rank function F̄(d̄) (blue) and its quadratic fit a·d̄² (green).

    Parameters
    ----------
    curves : dict[str, (N, N) array]
        Pairwise distance matrix d̄ (Eq. 1) per dataset; one panel per dataset.
    path : str
    fit_fraction : float
        The fit uses the pairs in the lower ``fit_fraction`` of ranks ("relatively small d̄");
        the fitted range is marked by a dotted vertical line.

    Returns
    -------
    path : str
    """
    if not curves:
        raise MorphlibError("figures: plot_rank_fit needs at least one dataset")
    n = len(curves)
    ncol = min(columns, n)
    nrow = -(-n // ncol)
    fig = _new_figure(3.2 * ncol, 2.8 * nrow, dpi)
    for k, (name, dbar) in enumerate(curves.items()):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        d, rank = rank_function(np.asarray(dbar, dtype=float))
        fit = rank_fit(dbar, fit_fraction=fit_fraction)
        ax.plot(d, rank, color=BLUE, lw=1.6, label=r"$\bar F(\bar d)$ (rank)")
        x = np.linspace(0.0, fit["fit_max_d"], 200)
        ax.plot(x, fit["a"] * x**2, color=GREEN, lw=1.6, label=r"$a\bar d^2$ fit")
        x2 = np.linspace(fit["fit_max_d"], d[-1], 100)
        ax.plot(x2, np.minimum(fit["a"] * x2**2, 1.5), color=GREEN, lw=1.0, ls="--")
        ax.axvline(fit["fit_max_d"], color="0.5", lw=0.8, ls=":")
        ax.set_xlim(0.0, d[-1])
        ax.set_ylim(0.0, 1.05)
        ax.set_title(f"{name}\na={fit['a']:.3g}, rmse={fit['rmse']:.3f}", fontsize=9)
        ax.set_xlabel(r"$\bar d$", fontsize=9)
        if k % ncol == 0:
            ax.set_ylabel("normalised rank", fontsize=9)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save_figure(fig, path)


def plot_displacement(histories, path, log=False, dpi=100):
    """Figure 5: average vertex displacement per iteration.

    Parameters
    ----------
    histories : dict[str, sequence]
        Per label, one entry per iteration: either a number (the average displacement) or an
        array of per-frame values, drawn as their mean with a shaded min-max band.
    path : str
    log : bool
        Logarithmic y axis.

    Returns
    -------
    path : str
    """
    if not histories:
        raise MorphlibError("figures: plot_displacement needs at least one history")
    import matplotlib
    import matplotlib.cm
    import matplotlib.colors

    fig = _new_figure(5.0, 3.4, dpi)
    ax = fig.add_subplot(1, 1, 1)
    # many curves (e.g. one per frame): colour them in order and show a colour bar, not a legend
    many = len(histories) > 6
    cmap = matplotlib.colormaps["viridis"]
    for order, (label, values) in enumerate(histories.items()):
        rows = [np.atleast_1d(np.asarray(v, dtype=float)) for v in values]
        if not rows:
            continue
        it = np.arange(1, len(rows) + 1)
        mean = np.array([r.mean() for r in rows])
        color = cmap(order / max(len(histories) - 1, 1)) if many else None
        line, = ax.plot(it, mean, marker="o", ms=3, lw=1.5, label=str(label), color=color)
        if any(len(r) > 1 for r in rows):
            lo = np.array([r.min() for r in rows])
            hi = np.array([r.max() for r in rows])
            ax.fill_between(it, lo, hi, color=line.get_color(), alpha=0.18, lw=0)
    ax.set_xlabel("iteration")
    ax.set_ylabel("average displacement")
    if log:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    if many:
        labels = list(histories)
        mappable = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, len(labels) - 1))
        bar = fig.colorbar(mappable, ax=ax, ticks=[0, len(labels) - 1])
        bar.ax.set_yticklabels([str(labels[0]), str(labels[-1])], fontsize=8)
    else:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save_figure(fig, path)


def _camera(stacks, camera, azimuth, elevation, up):
    if camera is not None:
        return camera
    return render.Camera.fit([v for s in stacks for v in s], azimuth=azimuth,
                             elevation=elevation, up=up)


def plot_morph_strip(frames, F, path, title=None, n_columns=8, tile=(200, 150), azimuth=30.0,
                     elevation=15.0, up="y", camera=None, supersample=2, **render_kw):
    """A morph sequence as one strip: ``n_columns`` evenly spaced frames, one camera.

    Parameters
    ----------
    frames : (K, n, 3) array
    F : (m, 3) array
    path : str
    title : str, optional
    n_columns : int
        At most this many frames are shown (first and last always).
    tile : (H, W) of each frame
    azimuth, elevation, up : view, see :func:`morphlib.output.render.view_rotation`

    Returns
    -------
    path : str
    """
    frames = _stack(frames, "frames")
    cols = column_indices(len(frames), n_columns)
    cam = _camera([frames], camera, azimuth, elevation, up)
    img = render.render_strip(frames[cols], F, camera=cam, size=tile,
                              labels=_time_labels(cols, len(frames)), supersample=supersample,
                              **render_kw)
    return render.save_png(path, _title_band(img, title))


def plot_references(rows, F, path, tile=(200, 150), azimuth=30.0, elevation=15.0, up="y",
                    camera=None, supersample=2, title=None, **render_kw):
    """Figure 3: reference models, one row per variant (e.g. without / with local spaces).

    Parameters
    ----------
    rows : dict[str, (K, n, 3) array]
        Row label -> reference models (rows may have different K).
    F : (m, 3) array, or dict[str, (m, 3) array] per row
    path : str

    Returns
    -------
    path : str
    """
    if not rows:
        raise MorphlibError("figures: plot_references needs at least one row")
    labels = list(rows)
    stacks = [_stack(rows[k], f"references[{k!r}]") for k in labels]
    faces = [F[k] for k in labels] if isinstance(F, dict) else F
    cam = _camera(stacks, camera, azimuth, elevation, up)
    ncol = max(len(s) for s in stacks)
    img = render.render_grid(stacks, faces, camera=cam, size=tile, row_labels=labels,
                             col_labels=[f"ref {j + 1}" for j in range(ncol)],
                             supersample=supersample, **render_kw)
    return render.save_png(path, _title_band(img, title))


def plot_method_comparison(rows, F, path, columns=None, face_highlight=None, tile=(200, 150),
                           n_columns=8, azimuth=30.0, elevation=15.0, up="y", camera=None,
                           supersample=2, title=None, **render_kw):
    """Figures 4, 6-9: one row per method, columns are time steps, one camera for all.

    Parameters
    ----------
    rows : dict[str, (K, n, 3) array]
        Method name -> morph sequence (all with the same K).
    F : (m, 3) array, or dict[str, (m, 3) array] per method
    path : str
    columns : sequence of int, optional
        Frame indices to show; default ``column_indices(K, n_columns)``.
    face_highlight : dict[str, list of (m,) bool arrays], optional
        Per method, one mask per frame of the full sequence (e.g. self-intersecting faces),
        drawn in red.

    Returns
    -------
    path : str
    """
    if not rows:
        raise MorphlibError("figures: plot_method_comparison needs at least one method")
    labels = list(rows)
    stacks = [_stack(rows[k], f"rows[{k!r}]") for k in labels]
    K = len(stacks[0])
    if any(len(s) != K for s in stacks):
        raise MorphlibError("figures: all methods must have the same number of frames")
    cols = column_indices(K, n_columns) if columns is None else np.asarray(columns, dtype=int)
    if cols.size == 0 or cols.min() < 0 or cols.max() >= K:
        raise MorphlibError(f"figures: columns must index frames 0..{K - 1}")
    faces = [F[k] for k in labels] if isinstance(F, dict) else F
    highlight = None
    if face_highlight:
        highlight = []
        for k in labels:
            masks = face_highlight.get(k)
            if masks is not None and len(masks) != K:
                raise MorphlibError(f"figures: face_highlight[{k!r}] has {len(masks)} masks "
                                    f"for {K} frames")
            highlight.append(None if masks is None else [masks[c] for c in cols])
    cam = _camera(stacks, camera, azimuth, elevation, up)
    img = render.render_grid([s[cols] for s in stacks], faces, camera=cam, size=tile,
                             row_labels=labels, col_labels=_time_labels(cols, K),
                             highlight=highlight, supersample=supersample, **render_kw)
    return render.save_png(path, _title_band(img, title))


def _polygon(k, radius, center):
    if k == 1:
        return np.array([center], dtype=float)
    ang = np.pi / 2 + 2 * np.pi * np.arange(k) / k  # first vertex on top
    return np.stack([center[0] + radius * np.cos(ang), center[1] - radius * np.sin(ang)], 1)


def plot_cluster(vertices_cluster, interpolated, pairs, F, path, names=None, canvas=900,
                 azimuth=30.0, elevation=15.0, up="y", camera=None, supersample=2, title=None,
                 **render_kw):
    """Figure 2: one cluster's models on the corners of a polygon, interpolated models on edges.

    Parameters
    ----------
    vertices_cluster : (k, n, 3) array
        The cluster's database models, placed on the corners of a regular k-gon.
    interpolated : (p, n, 3) array
        Models interpolated between pairs of cluster models (p may be 0).
    pairs : sequence of p tuples ``(i, j)`` or ``(i, j, t)``
        Interpolated model ``q`` lies between cluster models ``i`` and ``j`` at parameter ``t``
        (0 at ``i``); without ``t`` the models of one pair are spread evenly along its edge in
        the order given.
    F : (m, 3) array
    path : str
    names : list of k str, optional
        Labels of the cluster models.
    canvas : int
        Side of the square image in pixels.

    Returns
    -------
    path : str
    """
    from PIL import Image, ImageDraw

    cluster = _stack(vertices_cluster, "vertices_cluster")
    inter = np.asarray(interpolated, dtype=float)
    if inter.size == 0:
        inter = np.zeros((0,) + cluster.shape[1:])
    if inter.ndim != 3 or inter.shape[1:] != cluster.shape[1:]:
        raise MorphlibError(f"figures: interpolated must be (p, {cluster.shape[1]}, 3), got "
                            f"{np.shape(interpolated)}")
    pairs = [tuple(p) for p in pairs]
    if len(pairs) != len(inter):
        raise MorphlibError(f"figures: {len(pairs)} pairs for {len(inter)} interpolated models")
    k = len(cluster)
    params = []
    for q, p in enumerate(pairs):
        i, j = int(p[0]), int(p[1])
        if not (0 <= i < k and 0 <= j < k):
            raise MorphlibError(f"figures: pair {p} indexes outside the {k} cluster models")
        if len(p) > 2:
            params.append(float(p[2]))
        else:
            same = [r for r, s in enumerate(pairs) if {int(s[0]), int(s[1])} == {i, j}]
            params.append((same.index(q) + 1) / (len(same) + 1))
    S = int(canvas)
    big = round(0.2 * S) if k > 1 else round(0.5 * S)
    small = round(0.13 * S)
    corners = _polygon(k, 1.0, (0.0, 0.0))
    extent = max(float((corners.max(axis=0) - corners.min(axis=0)).max()), 1e-9)
    corners *= (S - 1.15 * big) / extent if k > 1 else 0.0
    corners += S / 2 - (corners.min(axis=0) + corners.max(axis=0)) / 2  # centre the polygon
    cam = _camera([cluster, inter], camera, azimuth, elevation, up)
    img = Image.new("RGB", (S, S), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    for i, j in {tuple(sorted((int(p[0]), int(p[1])))) for p in pairs}:
        draw.line([tuple(corners[i]), tuple(corners[j])], fill=(170, 170, 170), width=2)

    def paste(V, center, side):
        tile, mask = render.render_mesh(V, F, camera=cam, size=(side, side),
                                        supersample=supersample, return_mask=True, **render_kw)
        alpha = Image.fromarray((mask * 255).astype(np.uint8))
        img.paste(Image.fromarray(tile), (int(center[0] - side / 2), int(center[1] - side / 2)),
                  alpha)

    for q, p in enumerate(pairs):
        i, j, t = int(p[0]), int(p[1]), params[q]
        paste(inter[q], (1 - t) * corners[i] + t * corners[j], small)
    for i in range(k):
        paste(cluster[i], corners[i], big)
        if names is not None:
            c = corners[i]
            box = (int(c[0] - big / 2), int(c[1] + big / 2 - 6), int(c[0] + big / 2),
                   int(c[1] + big / 2 + 12))
            render._draw_text(img, str(names[i]), box, font_px=16)
    return render.save_png(path, _title_band(np.asarray(img), title))


def save_morph_gif(frames, F, path, fps=10, size=(320, 320), azimuth=30.0, elevation=15.0,
                   up="y", camera=None, supersample=2, **render_kw):
    """An animated GIF of a morph sequence, one camera for all frames.

    ``frames (K, n, 3)`` with faces ``F (m, 3)`` at ``fps`` frames per second, written atomically
    to ``path`` (:func:`morphlib.output.render.save_gif`); the camera frames all of them (unless a
    :class:`morphlib.output.render.Camera` is given) and ``render_kw`` go to the renderer. Returns
    ``path``.
    """
    frames = _stack(frames, "frames")
    cam = _camera([frames], camera, azimuth, elevation, up)
    images = [render.render_mesh(V, F, camera=cam, size=size, supersample=supersample,
                                 **render_kw) for V in frames]
    return render.save_gif(path, images, fps=fps)


def plot_realism_boxes(table, path, dpi=100):
    """Box plots of the visible plausibility protocol: per dataset (one column each; rows: mean and
    worst in-between frame), the per-pair ratio of every method's distance to the nearest held-out
    real pose over the best geometric baseline's. Below the dashed line at 1: closer to real poses.
    The captured motion (:data:`morphlib.evaluation.realism.CAPTURED`), where a dataset has it, is drawn in grey.

    Parameters
    ----------
    table : pandas.DataFrame
        Rows of :func:`morphlib.evaluation.realism.run_pairs` with a ``dataset`` column.
    path : str
    """
    from morphlib.evaluation.realism import CAPTURED

    datasets = list(dict.fromkeys(table["dataset"]))
    methods = list(dict.fromkeys(table["method"]))
    fig = _new_figure(1.5 + 0.5 * len(methods) * len(datasets), 6.6, dpi)
    for col, dataset in enumerate(datasets):
        part = table[table["dataset"] == dataset]
        pairs = len(part[["source", "target"]].drop_duplicates())
        shown = [m for m in methods if (part["method"] == m).any()]
        for row, (key, label) in enumerate((("mean_ratio", "mean frame"), ("worst_ratio", "worst frame"))):
            ax = fig.add_subplot(2, len(datasets), row * len(datasets) + col + 1)
            boxes = ax.boxplot([part.loc[part["method"] == m, key].dropna().to_numpy() for m in shown],
                               patch_artist=True)
            for method, box in zip(shown, boxes["boxes"]):
                # the captured motion is the yardstick, not a competitor
                box.set(facecolor="0.85" if method == CAPTURED else "white")
            ax.set_xticks(range(1, len(shown) + 1), [f"{m} (real)" if m == CAPTURED else m for m in shown],
                          rotation=60, ha="right", fontsize=8)
            ax.axhline(1.0, color="0.5", lw=0.8, ls="--")
            ax.set_title(f"{dataset} ({pairs} pairs): {label}", fontsize=9)
            if col == 0:
                ax.set_ylabel("ratio to best geometric", fontsize=9)
    fig.tight_layout()
    return _save_figure(fig, path)
