"""Scalable offline stage (issue 13): chunked alignment, randomized PCA, kNN graph, sparse
Affinity Propagation and sparse Dijkstra paths, checked against the dense implementations."""

import numpy as np
import pytest
import scipy.sparse as sp

from morphlib.errors import MorphlibError
from morphlib.geometry.align import align_database
from morphlib.offline.distance import distance_matrix
from morphlib.offline.prepare import ShapeSpaceDatabase, scalable_spaces, variant_spaces
from morphlib.online.path import ReferencePathFinder, SparseReferencePathFinder
from morphlib.online.plan import find_path
from morphlib.online.variants import variant_options
from morphlib.solvers.graph import dijkstra_dense, dijkstra_sparse
from morphlib.offline.scalable import (align_chunked, connect_components, exact_sq_distances, knn_graph, knn_recall,
                               prepare_scalable, randomized_pca, reduced_candidates, rerank)
from morphlib.offline.shape_space import cluster_shapes, sparse_affinity_propagation
from morphlib.synthetic import bent_cylinder_database


def database(N=40, seed=0):
    """(N, n, 3) bent and twisted cylinders at random angles, rotated and moved at random."""
    rng = np.random.default_rng(seed)
    V = bent_cylinder_database(rng.uniform(0.0, np.pi / 2, N), rng.uniform(-0.6, 0.6, N))[0]
    Q, _ = np.linalg.qr(rng.standard_normal((N, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    return np.einsum("kni,kji->knj", V, Q) + rng.normal(size=(N, 1, 3))


def complete_graph(V):
    G = sp.csr_matrix(distance_matrix(V))
    G.setdiag(0.0)
    G.eliminate_zeros()
    return G


def test_align_chunked_matches_align_database():
    V = database(23)
    dense, R, t = align_database(V, reference=3)
    out, R2, t2 = align_chunked(V, reference=3, chunk=5, dtype=np.float64)
    assert np.allclose(out, dense, atol=1e-12)
    assert np.allclose(R2, R) and np.allclose(t2, t)
    f32, _, _ = align_chunked(V, reference=3, chunk=7)
    assert f32.dtype == np.float32 and np.allclose(f32, dense, atol=1e-5)
    with pytest.raises(MorphlibError):
        align_chunked(V, reference=99)


def test_align_chunked_reads_a_memory_map(tmp_path):
    V = database(30, seed=11).astype(np.float32)
    np.save(tmp_path / "v.npy", V)
    mm = np.load(tmp_path / "v.npy", mmap_mode="r")
    a, R, t = align_chunked(mm, reference=4, chunk=7)  # its pages are released chunk by chunk
    b, R2, t2 = align_chunked(V, reference=4, chunk=30)
    assert np.allclose(a, b, atol=1e-6) and np.allclose(R, R2, atol=1e-12) and np.array_equal(mm, V)
    dense = align_database(V.astype(np.float64), reference=4)[0]
    assert a.dtype == np.float32 and np.allclose(a, dense, atol=1e-5)


def test_randomized_pca_matches_exact_svd():
    X = align_database(database(60))[0].reshape(60, -1)
    red = randomized_pca(X.astype(np.float32), n_components=5, n_iter=6, chunk=17)
    Xc = X - X.mean(0)
    s = np.linalg.svd(Xc, compute_uv=False)
    assert np.allclose(red.singular_values, s[:5], rtol=1e-3)
    # principal coordinates are the projections onto orthonormal directions
    assert np.allclose(red.components @ red.components.T, np.eye(5), atol=1e-5)
    assert np.allclose(red.coords, red.project(X), atol=1e-3 * s[0])
    # the rest of the variance is what the projection loses
    resid = Xc - (red.coords @ red.components).astype(np.float64)
    assert np.isclose((resid ** 2).sum(), (s[5:] ** 2).sum(), rtol=1e-2)


def test_knn_exact_rerank_and_recall():
    V = align_database(database(80, seed=1))[0]
    N, n = V.shape[:2]
    X = V.reshape(N, -1)
    d = distance_matrix(V, squared=True)
    np.fill_diagonal(d, np.inf)
    exact = np.argsort(d, axis=1, kind="stable")[:, :6]
    # all models as candidates: the re-ranking is the exact kNN, distances are Eq. 1
    allc = np.array([np.delete(np.arange(N), i) for i in range(N)])
    idx, dist = rerank(X, allc, 6, n)
    assert knn_recall(idx, exact) == 1.0
    assert np.allclose(dist, np.take_along_axis(d, exact, axis=1), rtol=1e-9)
    # principal coordinates give the candidates: high recall with a few candidates
    red = randomized_pca(X, n_components=8)
    cand = reduced_candidates(red.coords, 18)
    assert cand.shape == (N, 18) and not np.any(cand == np.arange(N)[:, None])
    idx, dist = rerank(X, cand, 6, n)
    assert knn_recall(idx, exact) >= 0.95
    # each distinct pair measured once (in threads too): the values of exact_sq_distances, bit for bit
    for X_ in (X, X.astype(np.float32)):
        full = exact_sq_distances(X_, np.arange(N), cand, n)
        for threads in (1, 3):
            i2, d2 = rerank(X_, cand, 6, n, threads=threads)
            assert np.array_equal(d2, np.take_along_axis(full, np.argsort(full, axis=1, kind="stable")[:, :6], 1))
            assert np.array_equal(i2, idx)
    # the k-d tree finds the same candidates as brute force (exact in the reduced space)
    tree = reduced_candidates(red.coords, 18, method="tree")
    assert all(set(a) == set(b) for a, b in zip(tree, cand))
    # one principal coordinate only: recall falls (the test would notice a broken re-rank)
    poor = rerank(X, reduced_candidates(randomized_pca(X, n_components=1).coords, 6), 6, n)[0]
    assert knn_recall(poor, exact) < knn_recall(idx, exact)


def test_knn_graph_symmetric_and_connected():
    V = align_database(np.concatenate([database(20, 2), database(20, 3) + 50.0]))[0]
    N, n = V.shape[:2]
    X = V.reshape(N, -1)
    full = distance_matrix(V)
    cand = np.array([np.delete(np.arange(N), i) for i in range(N)])
    idx, d = rerank(X, cand, 3, n)
    G = knn_graph(idx, d, N)
    assert (G != G.T).nnz == 0
    rows, cols = G.nonzero()
    assert np.allclose(G.data, full[G.nonzero()]) and not np.any(rows == cols)
    from scipy.sparse.csgraph import connected_components

    H = connect_components(G, X, n)
    assert connected_components(H, directed=False)[0] == 1
    assert (H != H.T).nnz == 0 and H.nnz > G.nnz
    assert np.allclose(H[H.nonzero()], full[H.nonzero()])


def test_sparse_affinity_propagation_equals_dense_on_complete_graph():
    V = database(60, seed=4)
    for similarity in ("distance", "squared"):  # the median preference of the same similarities
        dense = cluster_shapes(V, similarity=similarity)
        sparse = sparse_affinity_propagation(complete_graph(V), similarity=similarity)
        assert sparse.preference == pytest.approx(dense.preference, rel=1e-12)
        assert np.array_equal(sparse.labels, dense.labels)
        assert np.array_equal(sparse.exemplars, dense.exemplars)
    # on a kNN graph: every model in a cluster whose exemplar is a neighbour or reached by the graph
    prep = prepare_scalable(V, k=8, n_candidates=20, n_components=8, cluster=True)
    spaces = prep.spaces
    assert spaces.labels.shape == (60,) and 1 <= spaces.n_clusters < 60
    assert np.array_equal(spaces.labels[spaces.exemplars], np.arange(spaces.n_clusters))


def test_dijkstra_sparse_equals_dense():
    rng = np.random.default_rng(5)
    W = rng.uniform(0.1, 1.0, (30, 30))
    W = W + W.T
    W[rng.uniform(size=W.shape) < 0.6] = np.inf
    W = np.minimum(W, W.T)
    np.fill_diagonal(W, np.inf)
    W[0, 1] = W[1, 0] = 5.0  # connected through a costly edge at least
    W[np.arange(29), np.arange(1, 30)] = W[np.arange(1, 30), np.arange(29)] = np.minimum(
        W[np.arange(29), np.arange(1, 30)], 3.0)
    C = sp.csr_matrix(np.where(np.isfinite(W), W, 0.0))
    for s, t in ((0, 29), (7, 3)):
        assert dijkstra_sparse(C, s, t)[0] == dijkstra_dense(W, s, t)[0]
        assert np.isclose(dijkstra_sparse(C, s, t)[1], dijkstra_dense(W, s, t)[1])
    with pytest.raises(MorphlibError):
        dijkstra_sparse(sp.csr_matrix((3, 3)), 0, 2)


@pytest.mark.parametrize("edge_power", [1.0, 2.0])
def test_sparse_path_equals_dense_on_complete_graph(edge_power):
    V = align_database(database(40, seed=6))[0]
    labels = np.arange(40)
    dense = ReferencePathFinder(V, labels)
    prep = prepare_scalable(V, k=39, n_candidates=39, n_components=6, align=False)
    assert prep.graph.nnz == 40 * 39
    rng = np.random.default_rng(7)
    outside = V[5] + 0.02 * rng.standard_normal(V[5].shape)
    inner = 0
    for finder in (SparseReferencePathFinder(V, prep.graph, labels, prep.reduction, k=39),
                   SparseReferencePathFinder(V, prep.graph, labels, k=39)):
        for S, T in ((V[0], V[31]), (V[12], V[3]), (outside, V[20]), (V[9], V[9]), (outside, 1.01 * V[2])):
            a = dense.find(S, T, local_spaces=False, edge_power=edge_power)
            b = finder.find(S, T, local_spaces=False, edge_power=edge_power)
            assert [int(m[0]) for m in b.members] == [int(m[0]) for m in a.members]
            assert np.isclose(b.length, a.length, rtol=1e-9, atol=1e-15)
            assert np.array_equal(b.references, a.references)
            inner += a.n_references
    assert inner > 4


def test_pipeline_uses_the_sparse_graph():
    V = align_database(database(30, seed=8))[0]
    dense = variant_spaces(V, None, "chain")
    space_db = scalable_spaces(V, "chain", k=29, n_candidates=29, n_components=6)
    assert isinstance(space_db.finder, SparseReferencePathFinder) and space_db.graph.shape == (30, 30)
    options = variant_options("chain")[0]
    a = find_path(dense, V[0], V[17], **options)
    b = find_path(space_db, V[0], V[17], **options)
    assert [int(m[0]) for m in b.members] == [int(m[0]) for m in a.members] and a.n_references > 0
    # a ShapeSpaceDatabase built from arrays alone (as loaded from a file) picks the sparse finder
    bare = ShapeSpaceDatabase(space_db.vertices, space_db.provenance, space_db.labels,
                              space_db.exemplars, graph=space_db.graph)
    c = find_path(bare, V[0], V[17], **options)
    assert [int(m[0]) for m in c.members] == [int(m[0]) for m in a.members]


def test_sparse_finder_errors(monkeypatch):
    V = align_database(database(12, seed=9))[0]
    G = complete_graph(V)
    with pytest.raises(MorphlibError):
        SparseReferencePathFinder(V, G[:5, :5])
    finder = SparseReferencePathFinder(V, G, labels=np.arange(12) // 3)
    with pytest.raises(MorphlibError):
        finder.find(V[0][:10], V[1])
    # local spaces go to the dense finder on small databases, and are refused on large ones
    dense = ReferencePathFinder(V, np.arange(12) // 3).find(V[0], V[11])
    assert np.isclose(finder.find(V[0], V[11], local_spaces=True).length, dense.length)
    import morphlib.online.path

    monkeypatch.setattr(morphlib.online.path, "DENSE_LIMIT", 5)
    with pytest.raises(MorphlibError, match="local spaces"):
        SparseReferencePathFinder(V, G).find(V[0], V[11], local_spaces=True)


def test_max_references_thins_the_path_evenly():
    # a dense chain of models along one bend: the path walks through all of them
    V = align_database(bent_cylinder_database(np.linspace(0.0, np.pi / 2, 60))[0])[0]
    space_db = scalable_spaces(V, "chain", k=6, n_candidates=12, n_components=4)
    full = find_path(space_db, V[0], V[59], local_spaces=False, edge_power=2.0)
    assert [int(m[0]) for m in full.members] == list(range(1, 59))
    thin = space_db.finder.find(V[0], V[59], edge_power=2.0, max_references=5)
    kept = [int(m[0]) for m in thin.members]
    assert len(kept) == 5 and kept == sorted(kept)
    # even steps of the arc length (cumulative d̄ along the chain), within one step
    steps = np.sqrt(((V[1:] - V[:-1]) ** 2).sum(axis=(1, 2)) / V.shape[1])
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    assert np.all(np.abs(arc[kept] - np.linspace(0.0, arc[-1], 7)[1:-1]) <= steps.max())
    assert np.isclose(thin.length, full.length)
    assert np.array_equal(thin.references[1:-1], V[kept])


def blobs(N, seed, k=8):
    """Euclidean distances of N points around six centres in 5-D: (N, N) dense, and the connected
    symmetric kNN graph (k neighbours)."""
    rng = np.random.default_rng(seed)
    P = 3.0 * rng.normal(size=(6, 5))[rng.integers(0, 6, N)] + rng.normal(size=(N, 5))
    D = np.sqrt(((P[:, None] - P[None]) ** 2).sum(-1))
    idx = np.argsort(D, axis=1)[:, 1:k + 1]
    G = connect_components(knn_graph(idx, np.take_along_axis(D, idx, axis=1) ** 2, N), P, 1)
    return D, G


@pytest.mark.parametrize("N, damping, quantile", [(60, 0.5, 50), (150, 0.9, 50), (200, 0.9, 10)])
def test_sparse_affinity_propagation_matches_sklearn(N, damping, quantile):
    from sklearn.cluster import AffinityPropagation

    D, G = blobs(N, seed=N)
    S = -D ** 2
    preference = float(np.percentile(S[~np.eye(N, dtype=bool)], quantile))
    ref = AffinityPropagation(affinity="precomputed", preference=preference, damping=damping, max_iter=1000,
                              convergence_iter=50, random_state=0).fit(S)
    info = {}
    ours = sparse_affinity_propagation(sp.csr_matrix(D), preference=preference, damping=damping, max_iter=1000,
                                       convergence_iter=50, info=info, similarity="squared")
    assert info["converged"] and info["unstable"] == 0
    assert ours.n_iter == ref.n_iter_ < 1000
    assert sorted(ours.exemplars) == sorted(ref.cluster_centers_indices_)
    # the same partition (cluster ids differ only by numbering)
    assert np.array_equal(ours.exemplars[ours.labels], ref.cluster_centers_indices_[ref.labels_])
    # on a kNN graph: the messages of the dense form with very negative similarities off the graph
    # (the same iterations and exemplar count; members out of reach are assigned differently)
    Sg = np.where(G.toarray() > 0, S, -1e10)
    ref = AffinityPropagation(affinity="precomputed", preference=preference, damping=damping, max_iter=2000,
                              convergence_iter=50, random_state=0).fit(Sg)
    ours = sparse_affinity_propagation(G, preference=preference, damping=damping, max_iter=2000,
                                       convergence_iter=50, similarity="squared")
    assert ours.n_iter == ref.n_iter_ < 2000 and ours.n_clusters == len(ref.cluster_centers_indices_)


def test_sparse_affinity_propagation_fallback():
    # a kNN graph on which both this and scikit-learn's dense form oscillate at damping 0.7
    D, G = blobs(200, seed=200)
    preference = float(np.percentile(-D ** 2, 10))
    with pytest.raises(MorphlibError, match="did not converge"):
        sparse_affinity_propagation(G, preference=preference, damping=0.7, max_iter=600, convergence_iter=50,
                                    similarity="squared")
    info = {}
    with pytest.warns(RuntimeWarning, match="majority"):
        spaces = sparse_affinity_propagation(G, preference=preference, damping=0.7, max_iter=600,
                                             convergence_iter=50, fallback=True, info=info, similarity="squared")
    assert not info["converged"] and info["n_iter"] == 600 and info["unstable"] > 0
    assert spaces.n_iter == 600 and 1 <= spaces.n_clusters < 200
    assert np.array_equal(spaces.labels[spaces.exemplars], np.arange(spaces.n_clusters))
    assert sorted(np.concatenate(spaces.members)) == list(range(200))
    # before any exemplar emerges: the one of most evidence, every model reached along the graph
    with pytest.warns(RuntimeWarning):
        early = sparse_affinity_propagation(G, preference=preference, max_iter=3, convergence_iter=2,
                                            fallback=True, similarity="squared")
    assert early.n_clusters >= 1 and len(early.labels) == 200


# ------------------------------------------------------------------ small databases (Sec. 3.2)
def small_database(N=30, seed=0):
    """(N, n, 3) aligned bent and twisted cylinders (a coarse mesh) and their faces."""
    rng = np.random.default_rng(seed)
    V, F = bent_cylinder_database(rng.uniform(0.0, np.pi / 2, N), rng.uniform(-0.6, 0.6, N), n_around=8, n_along=10)
    return align_database(V)[0], F


def test_scalable_paper_spaces_upsample_and_cluster_as_the_dense_ones():
    V, F = small_database()
    dense = variant_spaces(V, F, "paper", show_progress=False)
    space_db = scalable_spaces(V, "paper", F=F, show_progress=False)
    M = dense.n_models
    assert M > len(V) + 10  # upsampled, beyond the k = 10 neighbours of a kNN graph
    # the dense stage's upsampled models, provenance and clusters (complete graph, dense AP settings)
    assert space_db.n_models == M and space_db.n_original == len(V)
    assert np.array_equal(space_db.provenance, dense.provenance)
    assert np.array_equal(space_db.vertices, dense.vertices)
    assert np.array_equal(space_db.upsample_labels, dense.upsample_labels)
    assert space_db.graph.shape == (M, M) and space_db.graph.nnz == M * (M - 1)
    assert np.array_equal(space_db.labels, dense.labels) and np.array_equal(space_db.exemplars, dense.exemplars)
    assert space_db.finder.k == M - 1
    # so the paths through the local spaces are the dense ones
    options = variant_options("paper")[0]
    inner = 0
    for a, b in ((0, 17), (3, 25), (11, 4)):
        expected = find_path(dense, V[a], V[b], **options)
        found = find_path(space_db, V[a], V[b], **options)
        assert np.array_equal(found.clusters, expected.clusters)
        assert np.isclose(found.length, expected.length, rtol=1e-9)
        assert np.allclose(found.references, expected.references, atol=1e-9)
        inner += expected.n_references
    assert inner >= 3
    # on the kNN graph (complete_max=0) the same upsampled models, other clusters
    knn = scalable_spaces(V, "paper", F=F, show_progress=False, complete_max=0)
    assert np.array_equal(knn.provenance, dense.provenance) and knn.graph.nnz < M * (M - 1)
    assert knn.finder.k == 10


def test_scalable_paper_spaces_upsample_only_small_databases():
    V, F = small_database(12, seed=1)
    # at max_size models or more, nothing is upsampled (the originals, as the dense stage)
    big = scalable_spaces(V, "paper", F=F, max_size=12, show_progress=False)
    dense = variant_spaces(V, F, "paper", max_size=12)
    assert big.n_models == dense.n_models == 12 and big.upsample_labels is None
    assert np.array_equal(big.provenance, dense.provenance) and np.array_equal(big.labels, dense.labels)
    # the variants of the original models are never upsampled
    assert scalable_spaces(V, "chain").n_models == 12
    with pytest.raises(MorphlibError, match="faces"):
        scalable_spaces(V, "paper")
    # models not aligned yet: aligned (float32) before upsampling, as by prepare(scalable=True)
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    moved = np.concatenate([V[:1], V[1:] @ (Q * np.sign(np.linalg.det(Q))).T + 1.0])
    here = scalable_spaces(moved, "paper", F=F, aligned=False, show_progress=False)
    small = variant_spaces(V, F, "paper", show_progress=False)
    assert np.array_equal(here.provenance, small.provenance)
    assert np.allclose(here.vertices, small.vertices, atol=1e-4)
