"""Upsampling (Sec. 3.2 step 1) and local shape spaces (Sec. 3.2 step 2)."""

import os
from math import comb

import numpy as np
import pytest

from morphlib.errors import MorphlibError
from morphlib.offline.shape_space import affinity_propagation, cluster_shapes, squared_distances
from morphlib.offline.upsample import upsample_database, upsampled_count
from morphlib.synthetic import bent_cylinder_database


def linear(V0, V1, F, t):
    return (1.0 - t) * V0 + t * V1


def three_groups():
    """Nine bent cylinders in three tight groups of bend angles."""
    angles = np.concatenate([c + np.array([-0.03, 0.0, 0.03]) for c in (0.0, 0.8, 1.6)])
    return bent_cylinder_database(angles=angles, n_around=8, n_along=10)


def test_squared_distances_eq1_on_translation():
    V, _ = bent_cylinder_database(angles=[0.0, 0.5], n_around=6, n_along=6)
    shifted = np.stack([V[0], V[0] + [0.3, -0.4, 0.0], V[1]])
    d = squared_distances(shifted)
    assert d[0, 1] == pytest.approx(0.25, rel=1e-10)  # |(0.3, -0.4, 0)|² for every vertex
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0)
    brute = np.mean(np.sum((shifted[0] - shifted[2]) ** 2, axis=1))
    assert d[0, 2] == pytest.approx(brute, rel=1e-10)


def test_clusters_recover_tight_groups():
    V, _ = three_groups()
    ss = cluster_shapes(V)
    assert ss.n_clusters == 3
    assert np.array_equal(ss.labels, np.repeat([0, 1, 2], 3))
    for k, members in enumerate(ss.members):
        assert ss.exemplars[k] in members
        assert np.array_equal(members, np.flatnonzero(ss.labels == k))
    # the exemplar of a group of three evenly spaced models is the middle one
    assert np.array_equal(ss.exemplars, [1, 4, 7])


def test_default_preference_is_median_offdiagonal_similarity():
    V, _ = three_groups()
    d = squared_distances(V)
    off = d[~np.eye(len(d), dtype=bool)]
    # the defaults: similarity -d̄ = -sqrt(d), the median of the similarities
    assert affinity_propagation(d).preference == pytest.approx(np.median(-np.sqrt(off)))
    assert affinity_propagation(d, similarity="squared").preference == pytest.approx(np.median(-off))
    assert affinity_propagation(d, preference="minimum").preference == pytest.approx(-np.sqrt(off.max()))
    assert affinity_propagation(d, preference=-0.25).preference == -0.25
    with pytest.raises(MorphlibError, match="unknown similarity"):
        affinity_propagation(d, similarity="cosine")
    with pytest.raises(MorphlibError, match="unknown preference"):
        affinity_propagation(d, preference="mean")


def test_nonconvergence_raises():
    d = np.random.default_rng(0).random((10, 10))
    with pytest.raises(MorphlibError, match="did not converge"):
        affinity_propagation(d + d.T, max_iter=3)


def test_bad_distance_matrix_raises():
    with pytest.raises(MorphlibError):
        affinity_propagation(np.ones((3, 2)))
    with pytest.raises(MorphlibError):
        affinity_propagation(np.full((2, 2), np.nan))


def test_single_model_is_one_cluster():
    ss = affinity_propagation(np.zeros((1, 1)))
    assert ss.n_clusters == 1 and ss.labels.tolist() == [0]


@pytest.mark.parametrize("N, damping, quantile", [(40, 0.5, 50), (150, 0.9, 50), (240, 0.9, 10), (120, 0.7, 90)])
def test_compiled_affinity_propagation_is_scikit_learns(N, damping, quantile, monkeypatch):
    # the compiled message passing runs scikit-learn's iterations: the same exemplars, labels and
    # iteration count, through affinity_propagation's compiled branch
    from sklearn.cluster import AffinityPropagation

    from morphlib.solvers import kernels
    import morphlib.offline.shape_space as shape_space

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(N)
    P = 3.0 * rng.normal(size=(5, 4))[rng.integers(0, 5, N)] + rng.normal(size=(N, 4))
    d = ((P[:, None] - P[None]) ** 2).sum(-1)
    preference = float(np.percentile(-d[~np.eye(N, dtype=bool)], quantile))
    ref = AffinityPropagation(affinity="precomputed", preference=preference, damping=damping, max_iter=1000,
                              convergence_iter=50, random_state=3).fit(-d)
    centres, labels, converged, n_iter = shape_space._compiled_affinity_propagation(
        -d, preference, damping, 1000, 50, 3)
    assert converged and n_iter == ref.n_iter_ < 1000
    assert np.array_equal(centres, ref.cluster_centers_indices_) and np.array_equal(labels, ref.labels_)
    monkeypatch.setattr(shape_space, "AP_COMPILED_MIN", 1)
    compiled = affinity_propagation(d, preference=preference, damping=damping, convergence_iter=50, random_state=3,
                                    similarity="squared")
    assert np.array_equal(np.sort(compiled.exemplars), np.sort(ref.cluster_centers_indices_))
    monkeypatch.setattr(shape_space, "AP_COMPILED_MIN", N + 1)
    plain = affinity_propagation(d, preference=preference, damping=damping, convergence_iter=50, random_state=3,
                                 similarity="squared")
    assert np.array_equal(compiled.labels, plain.labels) and np.array_equal(compiled.exemplars, plain.exemplars)
    assert compiled.n_iter == plain.n_iter
    # fewer iterations than the convergence window: the same error on both branches
    for threshold in (1, N + 1):
        monkeypatch.setattr(shape_space, "AP_COMPILED_MIN", threshold)
        with pytest.raises(MorphlibError, match="did not converge"):
            affinity_propagation(d, preference=preference, damping=damping, max_iter=40, convergence_iter=50,
                                 similarity="squared")


def test_upsampled_count_and_provenance(capsys):
    V, F = three_groups()
    up = upsample_database(V, F, interpolate=linear)
    sizes = np.bincount(up.labels)
    assert len(up.vertices) == len(V) + sum(comb(int(s), 2) for s in sizes) == 18
    assert np.array_equal(up.vertices[: len(V)], V)
    assert np.array_equal(up.provenance[: len(V), 0], np.arange(len(V)))
    assert np.all(up.provenance[: len(V), 1] == -1)
    assert up.is_original.sum() == len(V)
    for row, (i, j) in zip(up.vertices[len(V):], up.provenance[len(V):]):
        assert i < j and up.labels[i] == up.labels[j]
        assert np.allclose(row, 0.5 * (V[i] + V[j]))
    pairs = {tuple(p) for p in up.provenance[len(V):].tolist()}
    expected = {(i, j) for i in range(9) for j in range(i + 1, 9) if i // 3 == j // 3}
    assert pairs == expected
    assert capsys.readouterr().err == ""  # progress bars only on a terminal (morphlib.progress)


def two_pairs():
    """Four translated copies of one mesh at x = -3, -2, 2, 3: d̄ = |x_i - x_j| exactly."""
    V, F = bent_cylinder_database(angles=[0.3], n_around=6, n_along=5)
    x = np.array([-3.0, -2.0, 2.0, 3.0])
    return V[0] + np.stack([x, 0 * x, 0 * x], axis=1)[:, None, :], F


def test_similarity_choice_changes_the_clusters_predictably():
    # the same preference, 7 in d̄ units (-7 for -d̄, -49 for -d̄²): with -d̄ two exemplars
    # (1 + 1 + 2·7 = 16) beat one (1 + 4 + 5 + 7 = 17); with -d̄² one exemplar
    # (1 + 16 + 25 + 49 = 91) beats two (1 + 1 + 2·49 = 100)
    V, F = two_pairs()
    d = squared_distances(V)
    assert d[0, 2] == pytest.approx(25.0)
    split = affinity_propagation(d, similarity="distance", preference=-7.0)
    merged = affinity_propagation(d, similarity="squared", preference=-49.0)
    assert split.labels.tolist() == [0, 0, 1, 1] and merged.labels.tolist() == [0, 0, 0, 0]
    # passed through the upsampling (step 1) and the local spaces (step 2)
    for similarity, preference, sizes in (("distance", -7.0, [2, 2]), ("squared", -49.0, [4])):
        up = upsample_database(V, F, interpolate=linear, similarity=similarity, preference=preference)
        assert up.clusters.sizes.tolist() == sizes
        assert len(up.vertices) == upsampled_count(sizes) == 4 + sum(comb(s, 2) for s in sizes)
        from morphlib.offline.prepare import cluster

        spaces = cluster(upsample_database(V, F, interpolate=linear, max_size=0), preference=preference,
                         similarity=similarity)
        assert np.array_equal(spaces.labels, up.labels)


def test_damping_is_passed_through(monkeypatch):
    # twelve random points on which a short convergence window stops damping 0.9 at other
    # exemplars than 0.5: each equals scikit-learn's own run at that damping
    from sklearn.cluster import AffinityPropagation

    P = np.random.default_rng(2).normal(size=(12, 2))
    d = ((P[:, None] - P[None]) ** 2).sum(-1)
    labels = {}
    for damping in (0.5, 0.9):
        ours = affinity_propagation(d, damping=damping, max_iter=200, convergence_iter=15, similarity="squared")
        ref = AffinityPropagation(affinity="precomputed", preference=float(np.median(-d[~np.eye(12, dtype=bool)])),
                                  damping=damping, max_iter=200, convergence_iter=15, random_state=0).fit(-d)
        assert np.array_equal(np.sort(ours.exemplars), np.sort(ref.cluster_centers_indices_))
        labels[damping] = ours.labels
    assert not np.array_equal(labels[0.5], labels[0.9])
    # the upsampling hands its settings to the clustering
    import morphlib.offline.upsample as upsample

    seen = []

    def recording(vertices, **kwargs):
        seen.append(kwargs)
        return cluster_shapes(vertices, **kwargs)

    monkeypatch.setattr(upsample, "cluster_shapes", recording)
    V, F = three_groups()
    upsample_database(V, F, interpolate=linear, damping=0.5, similarity="squared", preference="minimum")
    assert {k: seen[0][k] for k in ("damping", "similarity", "preference")} == \
        {"damping": 0.5, "similarity": "squared", "preference": "minimum"}


def test_upsampled_count_is_the_originals_plus_the_pairs():
    assert upsampled_count([3, 2, 1]) == 6 + 3 + 1 + 0
    assert upsampled_count([]) == 0
    V, F = three_groups()
    up = upsample_database(V, F, interpolate=linear)
    assert len(up.vertices) == upsampled_count(up.clusters.sizes) == 18


def test_upsample_passes_t_and_kwargs():
    V, F = three_groups()
    seen = []

    def stand_in(V0, V1, F_, t, scale=1.0):
        seen.append((t, scale))
        return scale * linear(V0, V1, F_, t)

    up = upsample_database(V, F, interpolate=stand_in, t=0.25, scale=2.0, show_progress=False)
    i, j = up.provenance[-1]
    assert np.allclose(up.vertices[-1], 2.0 * (0.75 * V[i] + 0.25 * V[j]))
    assert set(seen) == {(0.25, 2.0)} and up.t == 0.25


def test_large_database_not_upsampled():
    V, F = three_groups()
    up = upsample_database(V, F, max_size=5, interpolate=linear)
    assert np.array_equal(up.vertices, V) and up.labels is None and not up.upsampled


def test_wrong_interpolator_output_raises():
    V, F = three_groups()
    with pytest.raises(MorphlibError, match="interpolator"):
        upsample_database(V, F, interpolate=lambda a, b, F, t: a[:-1], show_progress=False)


def test_upsample_deterministic():
    V, F = three_groups()
    a = upsample_database(V, F, interpolate=linear, show_progress=False)
    b = upsample_database(V, F, interpolate=linear, show_progress=False)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.provenance, b.provenance)


def test_upsample_with_real_arap_interpolation():
    interpolate = pytest.importorskip("morphlib.online.interpolate",
                                      reason="morphlib.online.interpolate not written yet")
    if not hasattr(interpolate, "arap_interpolate_pair"):
        pytest.skip("morphlib.online.interpolate has no arap_interpolate_pair yet")
    V, F = bent_cylinder_database(angles=[0.0, 0.05, 1.5, 1.55], n_around=6, n_along=8)
    up = upsample_database(V, F, show_progress=False)
    assert len(up.vertices) == len(V) + sum(comb(int(s), 2) for s in np.bincount(up.labels))
    d = squared_distances(up.vertices)
    for k, (i, j) in enumerate(up.provenance):
        if j >= 0:  # the half-way model lies between its two parents
            assert max(d[k, i], d[k, j]) < d[i, j]


def _die(task):
    os._exit(3)


def test_dead_worker_is_an_error_not_a_hang(monkeypatch):
    """A worker killed mid-task (e.g. by the kernel's out-of-memory killer) must end the
    upsampling with a clear error; multiprocessing.Pool.imap would wait for its task forever."""
    import morphlib.offline.upsample as upsample

    if "fork" not in __import__("multiprocessing").get_all_start_methods():
        pytest.skip("needs the fork start method (the patched task is inherited)")
    monkeypatch.setattr(upsample, "_interpolate_block", _die)
    V, F = bent_cylinder_database()
    with pytest.raises(MorphlibError, match="worker process died"):
        upsample_database(V, F, show_progress=False, workers=2)


def test_prior_upsampling_gives_the_same_models_and_skips_shared_clusters(tmp_path, monkeypatch):
    from morphlib.io import results
    from morphlib.offline import upsample
    from morphlib.offline.upsample import PriorUpsampling

    V, F = bent_cylinder_database(angles=[0.0, 0.05, 0.1, 1.2, 1.25, 1.3, 2.4, 2.45], n_around=6, n_along=8)
    # -d̄² similarities: three clusters, the one losing model 6 keeps a pair to interpolate
    full = upsample_database(V, F, show_progress=False, similarity="squared")
    settings = {"t": 0.5}
    results.save_upsampled(tmp_path / "full.npz", full, F, np.arange(len(V)), settings)
    kept = np.array([0, 1, 2, 3, 4, 5, 7])  # one model left out: its cluster changes, the others not
    alone = upsample_database(V[kept], F, show_progress=False, similarity="squared")
    prior = results.load_prior_upsampling(tmp_path / "full.npz", kept, settings)
    shared = prior.shared_pairs(alone.clusters)
    assert 0 < len(shared) < alone.clusters.n_clusters
    interpolated = []
    block = upsample._interpolate_block
    monkeypatch.setattr(upsample, "_interpolate_block", lambda task: interpolated.append(task[0]) or block(task))
    again = upsample_database(V[kept], F, show_progress=False, prior=prior, similarity="squared")
    # bit for bit what the upsampling alone gives, with only the clusters not shared interpolated
    assert np.array_equal(again.vertices, alone.vertices) and np.array_equal(again.provenance, alone.provenance)
    assert set(interpolated) == set(range(alone.clusters.n_clusters)) - set(shared)
    # other settings, or a prior that is not upsampled, are not reused
    assert results.load_prior_upsampling(tmp_path / "full.npz", kept, {"t": 0.25}) is None
    results.save_upsampled(tmp_path / "none.npz", upsample_database(V, F, max_size=2, show_progress=False), F,
                           np.arange(len(V)), settings)
    assert results.load_prior_upsampling(tmp_path / "none.npz", kept, settings) is None
    # the same members with another exemplar (another interpolator) are not shared either
    exemplars = prior.exemplars.copy()
    for k, e in enumerate(exemplars):
        members = np.flatnonzero(prior.labels == prior.labels[e])
        exemplars[k] = members[members != e][0] if len(members) > 1 else e
    other = PriorUpsampling(prior.vertices, prior.provenance, prior.labels, exemplars, prior.index)
    assert not set(other.shared_pairs(alone.clusters)) & {c for c in shared if len(alone.clusters.members[c]) > 1}
