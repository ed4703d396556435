import os

import numpy as np
import pytest
from PIL import Image

from morphlib import synthetic
from morphlib.errors import MorphlibError
from morphlib.offline import distance
from morphlib.output import figures


@pytest.fixture(scope="module")
def cylinders():
    return synthetic.bent_cylinder_database(np.linspace(0.0, np.pi / 2, 6), n_around=8,
                                            n_along=10)


def read(path):
    assert os.path.getsize(path) > 0
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"))


def red_pixels(img):
    img = img.astype(int)
    return (img[..., 0] > img[..., 1] + 60) & (img[..., 0] > img[..., 2] + 60)


def test_rank_fit_is_the_distance_modules(cylinders):
    frames, _ = cylinders
    assert figures.rank_fit is distance.rank_fit
    fit = figures.rank_fit(distance.distance_matrix(frames))
    assert fit["a"] > 0 and 0 <= fit["rmse"] < 1


def test_plot_rank_fit_size(cylinders, tmp_path):
    frames, _ = cylinders
    rng = np.random.default_rng(0)
    curves = {"cyl": distance.distance_matrix(frames),
              "noise": distance.distance_matrix(rng.normal(size=(9, 20, 3)))}
    path = figures.plot_rank_fit(curves, tmp_path / "rank.png", dpi=50)
    img = read(path)
    assert img.shape == (140, 320, 3)
    # blue rank curve and green fit are both drawn
    px = img.astype(int)
    assert ((px[..., 2] > px[..., 0] + 80) & (px[..., 2] > 150)).sum() > 50
    assert ((px[..., 1] > px[..., 0] + 60) & (px[..., 1] > px[..., 2] + 40)).sum() > 50
    with pytest.raises(MorphlibError):
        figures.plot_rank_fit({}, tmp_path / "none.png")


def test_plot_displacement(tmp_path):
    hist = {"per frame": [np.array([1.0, 2.0, 3.0]) / k for k in range(1, 6)],
            "mean only": [0.5 / k for k in range(1, 6)]}
    img = read(figures.plot_displacement(hist, tmp_path / "disp.png", dpi=40))
    assert img.shape == (136, 200, 3)
    read(figures.plot_displacement(hist, tmp_path / "disp_log.png", log=True, dpi=40))


def test_column_indices():
    cols = figures.column_indices(20, 8)
    assert len(cols) == 8 and cols[0] == 0 and cols[-1] == 19 and np.all(np.diff(cols) > 0)
    assert np.array_equal(figures.column_indices(5, 8), np.arange(5))


def test_morph_strip_size(cylinders, tmp_path):
    frames, F = cylinders
    plain = read(figures.plot_morph_strip(frames, F, tmp_path / "s.png", n_columns=4,
                                          tile=(40, 30), supersample=1))
    titled = read(figures.plot_morph_strip(frames, F, tmp_path / "t.png", title="morph",
                                           n_columns=4, tile=(40, 30), supersample=1))
    assert plain.shape[1] == 4 * 30 and titled.shape[1] == 4 * 30
    assert titled.shape[0] == plain.shape[0] + 26 > 40
    assert (plain < 250).any()


def test_references_and_method_comparison(cylinders, tmp_path):
    frames, F = cylinders
    img = read(figures.plot_references({"without": frames[[0, 5]], "with": frames[[0, 2, 5]]},
                                       F, tmp_path / "refs.png", tile=(40, 30), supersample=1))
    assert img.shape[0] > 80 and img.shape[1] > 90
    m = len(F)
    masks = [np.arange(m) % 3 == 0 for _ in frames]
    path = figures.plot_method_comparison({"ours": frames, "linear": frames[::-1]}, F,
                                          tmp_path / "cmp.png", columns=[0, 2, 5],
                                          face_highlight={"linear": masks}, tile=(40, 30),
                                          supersample=1)
    img = read(path)
    band = img.shape[0] - 80  # column-label band on top, then two 40-pixel rows
    assert img.shape[1] > 90 and band > 0
    assert red_pixels(img[band + 40:]).sum() > 20  # the highlighted row has red faces
    assert red_pixels(img[band:band + 40]).sum() == 0
    with pytest.raises(MorphlibError):
        figures.plot_method_comparison({"a": frames, "b": frames[:3]}, F, tmp_path / "x.png")
    with pytest.raises(MorphlibError):
        figures.plot_method_comparison({"a": frames}, F, tmp_path / "x.png", columns=[9])


def test_plot_cluster(cylinders, tmp_path):
    frames, F = cylinders
    pairs = [(0, 1), (0, 1), (1, 2, 0.5), (2, 0)]
    img = read(figures.plot_cluster(frames[[0, 3, 5]], frames[[1, 2, 4, 4]], pairs, F,
                                    tmp_path / "cl.png", names=["a", "b", "c"], canvas=200,
                                    supersample=1))
    assert img.shape == (200, 200, 3) and (img < 200).any()
    img = read(figures.plot_cluster(frames[:2], [], [], F, tmp_path / "two.png", canvas=120,
                                    title="pair", supersample=1))
    assert img.shape == (146, 120, 3)
    with pytest.raises(MorphlibError):
        figures.plot_cluster(frames[:2], frames[:1], [(0, 3)], F, tmp_path / "bad.png")


def test_save_morph_gif(cylinders, tmp_path):
    frames, F = cylinders
    path = figures.save_morph_gif(frames, F, tmp_path / "m.gif", fps=8, size=(30, 40))
    with Image.open(path) as im:
        assert im.n_frames == len(frames) and im.size == (40, 30)


def test_a_table_column_reads_back_without_pandas_as_written(tmp_path):
    import pandas as pd

    from morphlib.io import results

    frame = pd.DataFrame({"frame": range(4), "t": [0.0, 1 / 3, 2 / 3, 1.0], "self_intersections": [0, 7, 0, 12]})
    path = results.save_table(tmp_path / "m.frames.tsv", frame)
    counts = results.load_table_column(path, "self_intersections", dtype=np.int64)
    assert counts.dtype == np.int64 and counts.tolist() == [0, 7, 0, 12]
    np.testing.assert_allclose(results.load_table_column(path, "t"), pd.read_csv(path, sep="\t")["t"])
    with pytest.raises(MorphlibError, match="no column 'volume'"):
        results.load_table_column(path, "volume")


def test_comparison_searches_intersections_only_in_frames_the_metrics_count(tmp_path, monkeypatch):
    """With the metrics' per-frame counts, the exact self-intersection search runs only on the
    shown frames that have a pair, and the figure is the same as with the search on every frame."""
    import pandas as pd

    from morphlib.evaluation.experiments import Experiment
    from morphlib.io import results
    from morphlib.stages.evaluate import plot_experiment
    import morphlib.evaluation.intersections

    V, F = synthetic.icosphere(2)
    frames = np.stack([V * (1.0 + 0.05 * k) for k in range(6)])
    frames[3, :40] *= -0.2  # pushes a patch through the sphere: intersections in frame 3 only
    morph = tmp_path / "m.npz"
    results.save_morph(morph, frames, F, np.linspace(0, 1, 6))
    counts = [morphlib.evaluation.intersections.self_intersections(X, F) for X in frames]
    assert counts[3] > 0 and counts.count(0) == 5
    table = tmp_path / "m.frames.tsv"
    results.save_table(table, pd.DataFrame({"frame": range(6), "self_intersections": counts}))
    experiments = tmp_path / "e.json"
    results.save_experiments(experiments, {"x": Experiment("x", "showcase", 0, 1)}, ["a", "b"])
    searched = []
    real = morphlib.evaluation.intersections.self_intersecting_faces

    def spy(X, G, **kw):
        searched.append(X.copy())
        return real(X, G, **kw)

    monkeypatch.setattr(morphlib.evaluation.intersections, "self_intersecting_faces", spy)
    out = {}
    for name, tables in (("all", None), ("counted", [table])):
        searched.clear()
        fig, strip = tmp_path / f"{name}.png", tmp_path / f"{name}_strip.png"
        plot_experiment([morph], ["m"], experiments, "x", fig, [], strip, n_columns=6, frame_tables=tables)
        out[name] = (len(searched), np.asarray(Image.open(fig)))
    assert out["all"][0] == 6 and out["counted"][0] == 1
    assert np.array_equal(out["all"][1], out["counted"][1])
