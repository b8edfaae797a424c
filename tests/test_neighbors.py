"""The cell-grid neighbour list against brute-force references, and its overflow reporting."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jcmps  # noqa: F401  (enables float64)
from jcmps import neighbors
from jcmps.scenes.geometry import block

L0 = 0.01
RE = 3.1 * L0  # search radius
LOWER = (0.0, 0.0)
UPPER = (0.24, 0.24)


# ----------------------------------------------------------------------------------------------- particle sets


def jittered_lattice(rng, n=24, jitter=0.3):
    pos = block(0.0, 0.0, n, n, L0)
    return pos + rng.uniform(-jitter, jitter, pos.shape) * L0


def uniform_random(rng, n=600):
    lo, hi = np.array(LOWER), np.array(UPPER)
    return lo[:, None] + rng.uniform(0.0, 1.0, (2, n)) * (hi - lo)[:, None]


def clustered(rng, n_blobs=5, per_blob=120):
    """Several Gaussian blobs (dense cores, sparse tails), clipped into the domain."""
    centres = rng.uniform(0.04, 0.20, (n_blobs, 2))
    widths = rng.uniform(0.4, 2.0, n_blobs) * L0
    pts = [c[:, None] + w * rng.standard_normal((2, per_blob)) for c, w in zip(centres, widths)]
    pos = np.concatenate(pts, axis=1)
    return np.clip(pos, 1e-9, UPPER[0] - 1e-9)


SCENES = {"jittered_lattice": jittered_lattice, "uniform": uniform_random, "clustered": clustered}
SEEDS = {"jittered_lattice": 1, "uniform": 2, "clustered": 3}


def with_inactive(rng, n, fraction=0.15):
    active = np.ones(n, bool)
    active[rng.choice(n, int(fraction * n), replace=False)] = False
    return active


# ----------------------------------------------------------------------------------------------- references


def listed_sets(nl) -> list[set[int]]:
    """The valid (idx < N) entries of each row."""
    idx = np.asarray(nl.idx)
    n = idx.shape[0]
    return [set(row[row < n].tolist()) for row in idx]


def kdtree_sets(pos, active, radius) -> list[set[int]] | None:
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        return None
    pts = np.asarray(pos).T
    act = np.nonzero(active)[0]
    tree = cKDTree(pts[act])
    out = [set() for _ in range(pts.shape[0])]
    # query_ball_point uses a closed ball (≤ r); with random positions no pair sits exactly at r.
    for i, hits in zip(act, tree.query_ball_point(pts[act], radius)):
        out[i] = {int(act[h]) for h in hits if act[h] != i}
    return out


def true_cell_counts(pos, active, grid) -> np.ndarray:
    """Active particles in every run of three cells (ix, iy - 1 .. iy + 1) of one column: what
    ``cell_capacity`` must hold (NumPy, independent of the build)."""
    pos = np.asarray(pos)
    ix = np.clip(np.floor((pos[0] - grid.origin[0]) / grid.cell_size).astype(int), 0, grid.shape[0] - 1)
    iy = np.clip(np.floor((pos[1] - grid.origin[1]) / grid.cell_size).astype(int), 0, grid.shape[1] - 1)
    cell = (ix * grid.shape[1] + iy)[active]
    per_cell = np.bincount(cell, minlength=grid.n_cells).reshape(grid.shape)
    runs = per_cell.copy()
    runs[:, 1:] += per_cell[:, :-1]
    runs[:, :-1] += per_cell[:, 1:]
    return runs.reshape(-1)


def base_grid(radius=RE):
    return neighbors.make_grid(LOWER, UPPER, radius, L0, radius)


def build(pos, active, grid, radius=RE):
    return neighbors.build(jnp.asarray(pos), jnp.asarray(active), grid, radius)


def roomy(grid, pos, active, radius=RE):
    """The grid with capacities large enough for this particle set (no overflow possible)."""
    ref = neighbors.brute_force(pos, active, radius)
    return grid.with_capacity(
        cell_capacity=int(true_cell_counts(pos, active, grid).max()) + 1,
        max_neighbors=max(len(s) for s in ref) + 1,
    )


# ----------------------------------------------------------------------------------------------- exactness


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_matches_brute_force(scene):
    rng = np.random.default_rng(SEEDS[scene])
    pos = SCENES[scene](rng)
    n = pos.shape[1]
    active = with_inactive(rng, n)
    grid = roomy(base_grid(), pos, active)
    nl = build(pos, active, grid)

    assert not bool(nl.cell_overflow)
    assert not bool(nl.list_overflow)
    ref = neighbors.brute_force(pos, active, RE)
    got = listed_sets(nl)
    bad = [i for i in range(n) if got[i] != ref[i]]
    assert not bad, f"{len(bad)} rows differ, first {bad[0]}: got {sorted(got[bad[0]])}, want {sorted(ref[bad[0]])}"
    np.testing.assert_array_equal(np.asarray(nl.count), [len(s) for s in ref])
    assert int(nl.max_count) == max(len(s) for s in ref)
    assert int(nl.max_cell_count) == int(true_cell_counts(pos, active, grid).max())

    # Valid entries are packed at the front of each row, no duplicates, sentinel N after them.
    idx = np.asarray(nl.idx)
    for i in range(n):
        k = len(ref[i])
        assert np.all(idx[i, :k] < n) and np.all(idx[i, k:] == n)
        assert len(set(idx[i, :k].tolist())) == k

    kd = kdtree_sets(pos, active, RE)
    if kd is None:
        pytest.skip("scipy not available: brute-force check done, cKDTree check skipped")
    assert got == kd


def test_brute_force_is_symmetric_and_kdtree_agrees():
    """The reference itself: symmetric, no self pairs, inactive excluded, agrees with cKDTree."""
    rng = np.random.default_rng(7)
    pos = uniform_random(rng, 400)
    active = with_inactive(rng, 400)
    ref = neighbors.brute_force(pos, active, RE)
    for i, s in enumerate(ref):
        assert i not in s
        assert all(i in ref[j] for j in s)
        if not active[i]:
            assert not s
        assert all(active[j] for j in s)
    kd = kdtree_sets(pos, active, RE)
    if kd is None:
        pytest.skip("scipy not available")
    assert ref == kd


def test_small_radius_on_larger_cells():
    """A search radius smaller than the cell side (one list shared by several radii) is still exact."""
    rng = np.random.default_rng(3)
    pos = jittered_lattice(rng, 20, 0.25)
    active = with_inactive(rng, pos.shape[1], 0.1)
    grid = roomy(base_grid(RE), pos, active, RE)
    nl = build(pos, active, grid, 2.1 * L0)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    assert listed_sets(nl) == neighbors.brute_force(pos, active, 2.1 * L0)


def test_cell_smaller_than_radius_is_refused():
    grid = neighbors.make_grid(LOWER, UPPER, 2.0 * L0, L0, 2.0 * L0)
    pos = block(0.0, 0.0, 4, 4, L0)
    with pytest.raises(ValueError):
        build(pos, np.ones(16, bool), grid, RE)


# ----------------------------------------------------------------------------------------------- masks


def test_inside_is_the_half_open_domain():
    grid = base_grid()
    lo, hi = grid.origin, grid.upper
    pts = np.array(
        [
            [lo[0], lo[1]],  # lower corner: inside
            [hi[0], 0.1],  # upper x face: outside
            [0.1, hi[1]],  # upper y face: outside
            [np.nextafter(hi[0], 0.0), np.nextafter(hi[1], 0.0)],  # just below the upper corner: inside
            [lo[0] - 1e-12, 0.1],  # just below the lower x face: outside
            [0.1, -0.05],
            [0.1, 0.1],
        ]
    ).T
    want = [True, False, False, True, False, False, True]
    np.testing.assert_array_equal(np.asarray(neighbors.inside(jnp.asarray(pts), grid)), want)


def test_inactive_and_outside_particles_are_excluded():
    """Particles masked inactive, or outside the domain (active & inside), neither have nor are neighbours."""
    rng = np.random.default_rng(11)
    grid = base_grid()
    inner = jittered_lattice(rng, 20, 0.3) + 0.02  # inside the domain, within reach of its faces
    # Particles that left the domain, some of them right next to the fluid (within the search radius).
    outside = np.stack([rng.uniform(-0.02, 0.0, 40), rng.uniform(0.0, 0.24, 40)])
    top = grid.upper[1]  # make_grid rounds the domain up to whole cells
    beyond = np.stack([rng.uniform(0.0, 0.24, 40), top + rng.uniform(0.0, 0.02, 40)])
    pos = np.concatenate([inner, outside, beyond], axis=1)
    n = pos.shape[1]
    flagged = with_inactive(rng, n, 0.1)
    is_inside = np.asarray(neighbors.inside(jnp.asarray(pos), grid))
    assert not is_inside[inner.shape[1]:].any() and is_inside[: inner.shape[1]].all()
    active = flagged & is_inside
    excluded = ~active
    assert excluded.sum() > 80

    # Sanity: without the mask some outside particles would be neighbours of inside ones.
    unmasked = neighbors.brute_force(pos, flagged, RE)
    assert any(j >= inner.shape[1] for i in range(inner.shape[1]) for j in unmasked[i])

    nl = build(pos, active, roomy(grid, pos, active))
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    idx = np.asarray(nl.idx)
    count = np.asarray(nl.count)
    assert np.all(idx[excluded] == n), "excluded particles must have no neighbours"
    assert np.all(count[excluded] == 0)
    listed = idx[idx < n]
    assert not np.isin(listed, np.nonzero(excluded)[0]).any(), "excluded particles must not be neighbours"
    assert listed_sets(nl) == neighbors.brute_force(pos, active, RE)


def test_active_particles_outside_the_grid_are_clipped_into_boundary_cells():
    """The contract is 'all pairs of active particles within radius': particles just outside the domain are
    binned into the boundary cells and still found (pairs within one cell side stay in adjacent cells)."""
    rng = np.random.default_rng(5)
    grid = base_grid()
    pos = uniform_random(rng, 500)
    pos = pos * 1.1 - 0.012  # spills a little over every face
    active = np.ones(pos.shape[1], bool)
    assert not np.asarray(neighbors.inside(jnp.asarray(pos), grid)).all()
    nl = build(pos, active, roomy(grid, pos, active))
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    assert listed_sets(nl) == neighbors.brute_force(pos, active, RE)


# ----------------------------------------------------------------------------------------------- overflow


@pytest.mark.parametrize("scene", ["clustered", "uniform"])
def test_cell_overflow_is_reported(scene):
    rng = np.random.default_rng(21 if scene == "clustered" else 22)
    pos = SCENES[scene](rng)
    active = with_inactive(rng, pos.shape[1])
    grid = base_grid()
    fullest = int(true_cell_counts(pos, active, grid).max())
    ref = neighbors.brute_force(pos, active, RE)
    k = max(len(s) for s in ref) + 1

    for cap in (1, fullest // 2, fullest - 1):
        nl = build(pos, active, grid.with_capacity(cell_capacity=max(cap, 1), max_neighbors=k))
        assert bool(nl.cell_overflow), f"capacity {cap} < fullest cell {fullest} not reported"
        assert int(nl.max_cell_count) == fullest
        # Whatever was found is still a true neighbour (truncation may drop pairs, never invent them).
        got = listed_sets(nl)
        assert all(got[i] <= ref[i] for i in range(len(ref)))

    nl = build(pos, active, grid.with_capacity(cell_capacity=fullest, max_neighbors=k))
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    assert int(nl.max_cell_count) == fullest
    assert listed_sets(nl) == ref


@pytest.mark.parametrize("scene", ["clustered", "jittered_lattice"])
def test_list_overflow_is_reported(scene):
    rng = np.random.default_rng(31 if scene == "clustered" else 32)
    pos = SCENES[scene](rng)
    n = pos.shape[1]
    active = with_inactive(rng, n)
    grid = base_grid()
    cap = int(true_cell_counts(pos, active, grid).max())
    ref = neighbors.brute_force(pos, active, RE)
    true_count = np.array([len(s) for s in ref])
    kmax = int(true_count.max())

    for k in (1, kmax // 2, kmax - 1):
        nl = build(pos, active, grid.with_capacity(cell_capacity=cap, max_neighbors=max(k, 1)))
        assert not bool(nl.cell_overflow)
        assert bool(nl.list_overflow), f"max_neighbors {k} < {kmax} not reported"
        assert int(nl.max_count) == kmax
        np.testing.assert_array_equal(np.asarray(nl.count), true_count)
        idx = np.asarray(nl.idx)
        assert idx.shape == (n, max(k, 1))
        got = listed_sets(nl)
        # Rows are truncated to the first K true neighbours.
        for i in range(n):
            assert got[i] <= ref[i]
            assert len(got[i]) == min(true_count[i], max(k, 1))

    nl = build(pos, active, grid.with_capacity(cell_capacity=cap, max_neighbors=kmax))
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    assert int(nl.max_count) == kmax
    assert listed_sets(nl) == ref


def test_no_flag_means_exact():
    """Over a sweep of capacities, the flags are set exactly when a capacity is short, and unflagged lists are
    exact."""
    rng = np.random.default_rng(41)
    pos = clustered(rng, 3, 80)
    active = with_inactive(rng, pos.shape[1])
    grid = base_grid()
    fullest = int(true_cell_counts(pos, active, grid).max())
    ref = neighbors.brute_force(pos, active, RE)
    kmax = max(len(s) for s in ref)
    for cap in (fullest - 1, fullest, fullest + 3):
        for k in (kmax - 1, kmax, kmax + 5):
            nl = build(pos, active, grid.with_capacity(cell_capacity=cap, max_neighbors=k))
            assert bool(nl.cell_overflow) == (cap < fullest)
            if cap >= fullest:
                assert bool(nl.list_overflow) == (k < kmax)
            if not bool(nl.cell_overflow) and not bool(nl.list_overflow):
                assert listed_sets(nl) == ref, f"unflagged list inexact at cell_capacity={cap}, max_neighbors={k}"


def test_make_grid_capacities_fit_a_lattice():
    """The default capacities of make_grid hold a regular lattice without overflow."""
    pos = block(0.0, 0.0, 24, 24, L0)
    active = np.ones(pos.shape[1], bool)
    grid = base_grid()
    assert grid.shape == (8, 8)
    assert grid.upper[0] >= UPPER[0] and grid.upper[1] >= UPPER[1]
    nl = build(pos, active, grid)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    assert int(nl.max_count) == 28  # lattice neighbours within 3.1 l0
    assert listed_sets(nl) == neighbors.brute_force(pos, active, RE)


# ----------------------------------------------------------------------------------------------- trimmed capacities


@pytest.mark.parametrize("re", [1.5, 2.1, 3.1, 4.0])
def test_lattice_count_matches_the_kernel_constants(re):
    """make_grid's N0 is the neighbour count of the lattice constants (an independent enumeration)."""
    from jcmps.kernels import lattice_constants

    assert neighbors.lattice_count(re) == lattice_constants(re).count


def test_trimmed_capacities_hold_a_compressed_jittered_lattice():
    """The default (trimmed) capacities, 52 slots per run of three cells and 37 list entries at re = 3.1 l0,
    hold a lattice compressed by 4 % in each direction and jittered by ±0.2 l0 without overflow, and the list is
    exactly the brute-force neighbour set; the returned cell coordinates are ``cell_coords``."""
    rng = np.random.default_rng(51)
    pos = block(0.0, 0.0, 24, 24, L0) * 0.96 + L0
    pos = pos + rng.uniform(-0.2, 0.2, pos.shape) * L0
    active = np.ones(pos.shape[1], bool)
    grid = base_grid()
    assert (grid.cell_capacity, grid.max_neighbors) == (52, 37)
    nl = build(pos, active, grid)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    ref = neighbors.brute_force(pos, active, RE)
    assert listed_sets(nl) == ref
    assert int(nl.max_cell_count) == int(true_cell_counts(pos, active, grid).max())
    assert int(nl.max_count) > 28  # compressed: more than the lattice's N0, still within the width
    ix, iy = neighbors.cell_coords(jnp.asarray(pos), grid)
    np.testing.assert_array_equal(np.asarray(nl.cell_xy[0]), np.asarray(ix))
    np.testing.assert_array_equal(np.asarray(nl.cell_xy[1]), np.asarray(iy))


# ----------------------------------------------------------------------------------------------- compaction


@pytest.mark.parametrize("length", [1, 37, 63, 64, 65, 156, 200])
def test_compact_lists_the_first_true_entries_in_order(length):
    """neighbors.compact against np.flatnonzero: word boundaries, empty and full masks, fewer/more than k."""
    import jax

    rng = np.random.default_rng(length)
    masks = [np.zeros(length, bool), np.ones(length, bool)] + [rng.random(length) < f for f in (0.05, 0.3, 0.7)]
    for k in (1, 12, 37):
        at, count = jax.vmap(lambda m: neighbors.compact(m, k))(jnp.asarray(np.stack(masks)))
        for m, a, c in zip(masks, np.asarray(at), np.asarray(count)):
            want = np.flatnonzero(m)[:k]
            assert c == m.sum()
            np.testing.assert_array_equal(a[: len(want)], want)
            assert np.all(a[len(want):] == length)


def test_kth_set_bit_high_bits():
    """Bit positions up to 63 of a uint64 (the sign bit of a signed word included)."""
    x = jnp.uint64((1 << 63) | (1 << 40) | 1)
    got = [int(neighbors.kth_set_bit(x, jnp.int32(q))) for q in range(3)]
    assert got == [0, 40, 63]
