"""RelocPath (Alg. 2): hand-built graphs, exact oracle vs brute force, batched JAX vs networkx."""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxretrieve.planning._relocpath import (
    TIE_TOL_M,
    RelocPathResult,
    path_length,
    reloc_path_gap,
    reloc_path_info_nx,
    reloc_path_nx,
    relocpath,
)
from jaxretrieve.scene._scene import SceneBatch, sample_scenes

M_SMALL = 8  # every hand-built graph is padded to this many slots: one compile for all of them
NEAR_TIE_M = 1e-5  # below this nx gap, float32 may pick either near-tied min-hop path


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def make_batch(xy, robot_xy, valid, target) -> SceneBatch:
    xy = np.asarray(xy, np.float32)
    b, m = xy.shape[:2]
    return SceneBatch(
        shelf_size=jnp.ones((b, 3), jnp.float32),
        robot_xy=jnp.asarray(robot_xy, jnp.float32).reshape(b, 2),
        camera_xyz=jnp.zeros((b, 3), jnp.float32),
        xy=jnp.asarray(xy),
        radius=jnp.full((b, m), 0.025, jnp.float32),
        height=jnp.full((b, m), 0.065, jnp.float32),
        valid=jnp.asarray(valid, bool).reshape(b, m),
        target=jnp.asarray(target, jnp.int32).reshape(b),
    )


def small_graph(n_obj, edges, obj_xy, robot_xy):
    """(M_SMALL + 1)^2 adjacency and node_xy; 'R' in `edges` is the robot node."""
    r = M_SMALL
    adj = np.zeros((r + 1, r + 1), bool)
    for u, v in edges:
        u, v = (r if u == "R" else u), (r if v == "R" else v)
        adj[u, v] = adj[v, u] = True
    xy = np.zeros((r + 1, 2))
    xy[:n_obj] = obj_xy
    xy[r] = robot_xy
    valid = np.zeros(r, bool)
    valid[:n_obj] = True
    return adj, xy, valid


def run_jax(adj, node_xy, valid, target) -> RelocPathResult:
    adj = np.asarray(adj, bool)
    if adj.ndim == 2:
        adj, node_xy, valid, target = adj[None], node_xy[None], valid[None], np.array([target])
    node_xy = np.asarray(node_xy)
    scenes = make_batch(node_xy[:, :-1], node_xy[:, -1], valid, target)
    return relocpath(scenes, jnp.asarray(adj))


def masked(adj, valid):
    ok = np.concatenate([valid, np.ones(valid.shape[:-1] + (1,), bool)], axis=-1)
    return adj & ok[..., :, None] & ok[..., None, :]


def check_both(adj, xy, valid, target, expected):
    """Oracle and JAX (B=1) give `expected` (None = unreachable); raw padding is -1."""
    assert reloc_path_nx(masked(adj, valid), xy, target) == expected
    res = run_jax(adj, xy, valid, target)
    exp = expected or []
    assert res.sequences() == [exp]
    seq = np.asarray(res.sequence)[0]
    assert seq.dtype == np.int32 and seq.shape == (M_SMALL,)
    assert seq[: len(exp)].tolist() == exp and np.all(seq[len(exp) :] == -1)
    assert int(res.n_relocated[0]) == len(exp)
    assert bool(res.reachable[0]) == (expected is not None)


# --------------------------------------------------------------------------------------------
# hand-built graphs
# --------------------------------------------------------------------------------------------


def test_chain():
    xy = [(0, 3), (0, 2), (0, 1), (5, 5)]
    adj, nxy, valid = small_graph(4, [("R", 2), (2, 1), (1, 0), (3, 0)], xy, (0, 0))
    check_both(adj, nxy, valid, 0, [2, 1, 0])


def test_min_hop_then_euclidean():
    # 2-hop via 1 (long) and via 2 (short); a 3-hop straight path via 3, 4 is shorter still.
    xy = [(0, 4), (3, 2), (1, 2), (0, 1.3), (0, 2.6)]
    edges = [("R", 1), (1, 0), ("R", 2), (2, 0), ("R", 3), (3, 4), (4, 0)]
    adj, nxy, valid = small_graph(5, edges, xy, (0, 0))
    check_both(adj, nxy, valid, 0, [2, 0])
    info = reloc_path_info_nx(adj, nxy, 0)
    assert info.hops == 2 and info.path == [M_SMALL, 2, 0]
    assert info.length == pytest.approx(2 * math.sqrt(5))
    assert info.gap == pytest.approx(2 * math.sqrt(13) - 2 * math.sqrt(5))


@pytest.mark.parametrize(
    "path_a, path_b",
    [((1, 5), (2, 3)), ((2, 3), (1, 5)), ((3, 1), (2, 5)), ((5, 4), (5, 3))],
)
def test_exact_tie_lexicographic(path_a, path_b):
    # Integer (3-4-5) geometry: both 3-hop paths are exactly 16 m long in float32 and float64.
    pos = {path_a[0]: (3, 4), path_a[1]: (6, 0), path_b[0]: (3, -4), path_b[1]: (9, -4)}
    if path_a[0] == path_b[0]:  # shared first node: second legs must then tie on their own
        pos = {5: (3, 4), 4: (6, 8), 3: (6, 0)}
        t_xy = (9, 4)  # 5 -> 4 -> t: 5 + 5, 5 -> 3 -> t: 5 + 5
    else:
        t_xy = (12, 0)
    xy = np.zeros((6, 2))
    xy[0] = t_xy
    for k, p in pos.items():
        xy[k] = p
    edges = [("R", path_a[0]), (path_a[0], path_a[1]), (path_a[1], 0)]
    edges += [("R", path_b[0]), (path_b[0], path_b[1]), (path_b[1], 0)]
    adj, nxy, valid = small_graph(6, edges, xy, (0, 0))
    expected = [*min(path_a, path_b), 0]
    check_both(adj, nxy, valid, 0, expected)
    info = reloc_path_info_nx(adj, nxy, 0)
    assert info.gap == 0.0 and info.length == info.second_length


def test_tie_tolerance_oracle():
    # Two 2-hop paths; the lexicographically larger one is shorter by `delta`.
    def best(delta):
        xy = np.array([[2.0, 0.0], [1.0, 1.0], [1.0, -1.0 + delta], [0.0, 0.0]])
        adj = np.zeros((4, 4), bool)
        for u, v in [(3, 1), (1, 0), (3, 2), (2, 0)]:
            adj[u, v] = adj[v, u] = True
        return reloc_path_nx(adj, xy, 0)

    assert best(0.0) == [1, 0]
    assert best(1e-13) == [1, 0]  # shorter by ~1.4e-13 m <= TIE_TOL_M: tied, lexicographic
    assert best(1e-6) == [2, 0]  # shorter by ~1.4e-6 m: strictly shorter wins
    assert TIE_TOL_M == 1e-9


def test_unreachable():
    xy = [(0, 3), (0, 2), (0, 1)]
    adj, nxy, valid = small_graph(3, [("R", 2), (2, 1)], xy, (0, 0))
    check_both(adj, nxy, valid, 0, None)
    assert reloc_path_gap(adj, nxy, 0) == math.inf
    # No edges at all.
    adj0 = np.zeros_like(adj)
    check_both(adj0, nxy, valid, 1, None)


def test_target_adjacent_to_robot():
    xy = [(0, 3), (0, 1), (0, 2)]
    edges = [("R", 0), ("R", 1), (1, 2), (2, 0), (1, 0)]
    adj, nxy, valid = small_graph(3, edges, xy, (0, 0))
    check_both(adj, nxy, valid, 0, [0])
    assert reloc_path_gap(adj, nxy, 0) == math.inf


def test_padded_slots_ignored():
    # Valid slots 0, 2, 5, 7 (not a prefix); padded slots 1 and 3 carry shortcut edges.
    xy = np.zeros((M_SMALL + 1, 2))
    xy[[0, 2, 5, 7]] = [(0, 4), (0, 1), (0, 2), (0, 3)]
    xy[[1, 3]] = [(0, 2), (1, 1)]
    valid = np.zeros(M_SMALL, bool)
    valid[[0, 2, 5, 7]] = True
    adj = np.zeros((M_SMALL + 1, M_SMALL + 1), bool)
    for u, v in [(8, 2), (2, 5), (5, 7), (7, 0), (8, 1), (1, 0), (8, 3), (3, 0)]:
        adj[u, v] = adj[v, u] = True
    check_both(adj, xy, valid, 0, [2, 5, 7, 0])
    # A padded target slot is unreachable even with an edge to the robot.
    res = run_jax(adj, xy, valid, 1)
    assert res.sequences() == [[]] and not bool(res.reachable[0])
    # Self-loops are ignored.
    adj2 = adj | np.eye(M_SMALL + 1, dtype=bool)
    check_both(adj2, xy, valid, 0, [2, 5, 7, 0])


def test_validation_errors():
    adj, nxy, valid = small_graph(2, [("R", 0)], [(0, 1), (0, 2)], (0, 0))
    scenes = make_batch(nxy[None, :-1], nxy[None, -1], valid[None], [0])
    with pytest.raises(ValueError, match="adjacency"):
        relocpath(scenes, jnp.zeros((1, M_SMALL, M_SMALL), bool))
    with pytest.raises(ValueError, match="adjacency"):
        relocpath(scenes, jnp.zeros((2, M_SMALL + 1, M_SMALL + 1), bool))
    with pytest.raises(ValueError, match="adjacency"):
        relocpath(scenes, jnp.zeros((1, M_SMALL + 1, M_SMALL + 1), jnp.int32))
    with pytest.raises(ValueError, match="xy"):
        relocpath(scenes.replace(xy=scenes.xy[:, :3]), jnp.asarray(adj[None]))
    with pytest.raises(ValueError, match="robot_xy"):
        relocpath(scenes.replace(robot_xy=scenes.robot_xy[0]), jnp.asarray(adj[None]))
    with pytest.raises(ValueError, match="target"):
        relocpath(scenes.replace(target=scenes.target[0]), jnp.asarray(adj[None]))
    with pytest.raises(ValueError, match="valid"):
        relocpath(scenes.replace(valid=scenes.valid[0]), jnp.asarray(adj[None]))
    with pytest.raises(ValueError, match="node_xy"):
        reloc_path_nx(adj, nxy[:-1], 0)
    with pytest.raises(ValueError, match="target"):
        reloc_path_nx(adj, nxy, M_SMALL)  # the robot node is not a target
    with pytest.raises(ValueError, match="adjacency"):
        reloc_path_nx(adj[:, :-1], nxy, 0)


def test_result_is_pytree_and_jits():
    adj, nxy, valid = small_graph(2, [("R", 1), (1, 0)], [(0, 2), (0, 1)], (0, 0))
    scenes = make_batch(nxy[None, :-1], nxy[None, -1], valid[None], [0])
    res = jax.jit(relocpath)(scenes, jnp.asarray(adj[None]))
    assert isinstance(res, RelocPathResult)
    assert len(jax.tree_util.tree_leaves(res)) == 3
    assert res.sequences() == [[1, 0]]
    assert res.reachable.dtype == jnp.bool_ and res.n_relocated.dtype == jnp.int32


# --------------------------------------------------------------------------------------------
# exact oracle vs brute force (enumerating nx.all_shortest_paths)
# --------------------------------------------------------------------------------------------


def brute_force(adj, xy, target):
    g = nx.from_numpy_array(adj.astype(int), create_using=nx.DiGraph)
    g.remove_edges_from(nx.selfloop_edges(g))
    robot = adj.shape[0] - 1
    try:
        paths = list(itertools.islice(nx.all_shortest_paths(g, robot, target), 20000))
    except nx.NetworkXNoPath:
        return None, math.inf
    assert len(paths) < 20000
    lens = sorted((path_length(xy, p), p) for p in paths)
    best = lens[0][0]
    choice = min(p for length, p in lens if length <= best + TIE_TOL_M)
    gap = lens[1][0] - best if len(lens) > 1 else math.inf
    return choice[1:], gap


def test_oracle_matches_brute_force():
    rng = np.random.default_rng(7)
    for k in range(400):
        m = int(rng.integers(2, 10))
        p = rng.choice([0.15, 0.3, 0.5, 0.8])
        a = np.triu(rng.random((m + 1, m + 1)) < p, 1)
        adj = a | a.T
        if k % 2:  # integer geometry: many exact ties
            xy = rng.integers(0, 3, size=(m + 1, 2)).astype(float)
        else:
            xy = rng.random((m + 1, 2))
        target = int(rng.integers(0, m))
        exp_seq, exp_gap = brute_force(adj, xy, target)
        info = reloc_path_info_nx(adj, xy, target)
        assert info.sequence == exp_seq
        if exp_seq is not None:
            assert info.hops == len(exp_seq)
            assert info.length == path_length(xy, info.path)
            assert info.gap == pytest.approx(exp_gap, abs=1e-12) or info.gap == exp_gap


# --------------------------------------------------------------------------------------------
# batched JAX vs networkx on random graphs
# --------------------------------------------------------------------------------------------

B_RANDOM = 4096
M_RANDOM = 20
DENSITIES = np.array([0.03, 0.06, 0.1, 0.15, 0.25, 0.4, 0.7])


@pytest.fixture(scope="module")
def positions():
    full = sample_scenes(11, B_RANDOM // 4, M_RANDOM)
    padded = sample_scenes(12, B_RANDOM // 4, 12, max_objects=M_RANDOM)
    return full, padded


def random_adjacency(rng, b, n, symmetric=True):
    p = rng.choice(DENSITIES, size=(b, 1, 1))
    a = rng.random((b, n, n)) < p
    if symmetric:
        a = np.triu(a, 1)
        a = a | a.transpose(0, 2, 1)
    return a


def tile_scenes(scenes: SceneBatch, reps: int) -> SceneBatch:
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x] * reps, axis=0), scenes)


def compare_with_nx(scenes: SceneBatch, adj: np.ndarray, *, exact_ties: bool = False):
    res = relocpath(scenes, jnp.asarray(adj))
    arrs = scenes.to_numpy()
    node_xy = np.concatenate(
        [arrs["xy"].astype(np.float64), arrs["robot_xy"][:, None].astype(np.float64)], axis=1
    )
    adj_m = masked(adj, arrs["valid"])
    seqs = res.sequences()
    raw = np.asarray(res.sequence)
    n_rel = np.asarray(res.n_relocated)
    reach = np.asarray(res.reachable)
    n_near = n_unreach = 0
    for i in range(adj.shape[0]):
        target = int(arrs["target"][i])
        info = reloc_path_info_nx(adj_m[i], node_xy[i], target)
        got = seqs[i]
        assert np.all(raw[i, len(got) :] == -1)
        if info.sequence is None:
            n_unreach += 1
            assert got == [] and not reach[i] and n_rel[i] == 0, i
            continue
        assert reach[i] and n_rel[i] == info.hops, i
        if got == info.sequence:
            continue
        assert not exact_ties and info.gap < NEAR_TIE_M, (i, got, info)
        n_near += 1
        path = [M_RANDOM, *got]
        assert got[-1] == target and len(got) == info.hops
        assert all(adj_m[i, u, v] for u, v in zip(path[:-1], path[1:], strict=True))
        assert path_length(node_xy[i], path) <= info.length + NEAR_TIE_M
    return n_near, n_unreach


def test_jax_matches_nx_random_full(positions):
    full, _ = positions
    rng = np.random.default_rng(1)
    scenes = tile_scenes(full, 4)
    adj = random_adjacency(rng, B_RANDOM, M_RANDOM + 1)
    n_near, n_unreach = compare_with_nx(scenes, adj)
    assert 0 < n_unreach < B_RANDOM // 2  # the densities give a mix of both outcomes
    assert n_near < B_RANDOM // 100


def test_jax_matches_nx_random_padded(positions):
    # 12 valid slots of 20; random edges also touch the padded slots and must be ignored.
    _, padded = positions
    rng = np.random.default_rng(2)
    scenes = tile_scenes(padded, 4)
    assert int(np.asarray(scenes.valid).sum(axis=1).max()) == 12
    adj = random_adjacency(rng, B_RANDOM, M_RANDOM + 1)
    compare_with_nx(scenes, adj)


def test_jax_matches_nx_random_directed_nonprefix(positions):
    # Directed edges and valid masks that are not a prefix.
    full, _ = positions
    rng = np.random.default_rng(3)
    b = B_RANDOM // 4
    valid = rng.random((b, M_RANDOM)) < 0.7
    target = np.array([rng.choice(np.flatnonzero(v)) if v.any() else 0 for v in valid])
    valid[np.arange(b), target] = True
    scenes = full.replace(valid=jnp.asarray(valid), target=jnp.asarray(target, jnp.int32))
    scenes = tile_scenes(scenes, 4)
    adj = random_adjacency(rng, B_RANDOM, M_RANDOM + 1, symmetric=False)
    compare_with_nx(scenes, adj)


def test_jax_matches_nx_exact_ties_collinear():
    # Collinear integer positions: every length is an exact small integer in float32 and
    # float64, so ties are exact and JAX must reproduce the lexicographic choice everywhere.
    rng = np.random.default_rng(4)
    b = B_RANDOM
    xy = np.zeros((b, M_RANDOM, 2), np.float32)
    xy[..., 0] = rng.integers(0, 8, size=(b, M_RANDOM))
    scenes = make_batch(
        xy, np.zeros((b, 2)), np.ones((b, M_RANDOM), bool), rng.integers(0, M_RANDOM, b)
    )
    adj = random_adjacency(rng, b, M_RANDOM + 1)
    n_near, _ = compare_with_nx(scenes, adj, exact_ties=True)
    assert n_near == 0


# --------------------------------------------------------------------------------------------
# property test
# --------------------------------------------------------------------------------------------


@st.composite
def graphs(draw):
    n_valid = draw(st.integers(1, M_SMALL))
    slots = sorted(draw(st.permutations(range(M_SMALL)))[:n_valid])
    valid = np.zeros(M_SMALL, bool)
    valid[slots] = True
    nodes = [*slots, M_SMALL]
    pairs = list(itertools.combinations(nodes, 2))
    bits = draw(st.lists(st.booleans(), min_size=len(pairs), max_size=len(pairs)))
    adj = np.zeros((M_SMALL + 1, M_SMALL + 1), bool)
    for (u, v), on in zip(pairs, bits, strict=True):
        adj[u, v] = adj[v, u] = on
    coord = st.floats(0.0, 1.0, allow_nan=False, width=32)
    xy = np.array(draw(st.lists(st.tuples(coord, coord), min_size=9, max_size=9)))
    target = draw(st.sampled_from(slots))
    extra = draw(st.sampled_from(pairs))
    return adj, xy, valid, target, extra


def bfs_hops(adj, target):
    g = nx.from_numpy_array(adj.astype(int))
    try:
        return nx.shortest_path_length(g, M_SMALL, target)
    except nx.NetworkXNoPath:
        return None


@settings(max_examples=150, deadline=None)
@given(graphs())
def test_property_valid_min_hop_and_monotone(case):
    adj, xy, valid, target, (u, v) = case
    adj2 = adj.copy()
    adj2[u, v] = adj2[v, u] = True
    res = run_jax(np.stack([adj, adj2]), np.stack([xy, xy]), np.stack([valid, valid]), [target] * 2)
    seqs = res.sequences()
    hops = []
    for a, seq, reach in zip((adj, adj2), seqs, np.asarray(res.reachable), strict=True):
        expected = bfs_hops(a, target)
        if expected is None:
            assert seq == [] and not reach
            hops.append(None)
            continue
        path = [M_SMALL, *seq]
        assert reach and seq[-1] == target and len(set(path)) == len(path)
        assert all(valid[s] for s in seq)
        assert all(a[p, q] for p, q in zip(path[:-1], path[1:], strict=True))
        assert len(seq) == expected
        hops.append(len(seq))
    if hops[0] is not None:
        assert hops[1] is not None and hops[1] <= hops[0]
