"""Cell-grid neighbour search with a fixed-width neighbour list.

Particles are binned into square cells of side ``cell_size`` (≥ the largest operator radius) over a fixed domain
and sorted by cell id c = ix · ny + iy, so that the three cells (ix, iy − 1), (ix, iy), (ix, iy + 1) of one column
are one contiguous run of the sorted order. The candidates of particle i are the three runs of columns ix − 1, ix,
ix + 1, each read through ``cell_capacity`` slots (the capacity of a *run of three cells*, not of one cell: the
fullest run of a lattice holds (⌊h/l0⌋ + 1)(⌊3h/l0⌋ + 1) particles, well below three times the fullest cell
because the three cells are rarely all full at once); they are filtered by distance and compacted, in candidate
order, into a dense ``(N, max_neighbors)`` index array with sentinel ``N``. Both capacities have static sizes, so
every step has static shapes; an overflow of either is *detected and returned*, never silently dropped: the time
loop then grows the capacity and redoes the chunk.

The list holds integers only, so it carries no gradient; distances are recomputed differentiably from positions
(``jcmps.operators.pair_geometry``).
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class CellGrid:
    """A static cell grid: lower corner ``origin``, cell side ``cell_size``, ``shape`` = (nx, ny) cells;
    ``cell_capacity`` slots per run of three consecutive cells of one column, ``max_neighbors`` list width."""

    origin: tuple[float, float]
    cell_size: float
    shape: tuple[int, int]
    cell_capacity: int
    max_neighbors: int

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def upper(self) -> tuple[float, float]:
        return (
            self.origin[0] + self.shape[0] * self.cell_size,
            self.origin[1] + self.shape[1] * self.cell_size,
        )

    def with_capacity(self, cell_capacity: int | None = None, max_neighbors: int | None = None) -> CellGrid:
        return CellGrid(
            self.origin,
            self.cell_size,
            self.shape,
            cell_capacity or self.cell_capacity,
            max_neighbors or self.max_neighbors,
        )

    def grown(self, cell_overflow: bool, list_overflow: bool, max_cell_count: int, max_count: int) -> CellGrid:
        """The capacities after an overflow: 25 % above the fullest three-cell run and the longest list seen, and at least
        4 more slots in whichever overflowed (never smaller than now)."""
        cells = max(self.cell_capacity, int(math.ceil(1.25 * int(max_cell_count))))
        width = max(self.max_neighbors, int(math.ceil(1.25 * int(max_count))))
        if cell_overflow:
            cells = max(cells, self.cell_capacity + 4)
        if list_overflow:
            width = max(width, self.max_neighbors + 4)
        return self.with_capacity(cells, width)


def lattice_count(radius: float) -> int:
    """Number of square-lattice points (unit spacing) at distance 0 < r < ``radius`` from a lattice point."""
    m = int(math.ceil(radius)) + 1
    a = np.arange(-m, m + 1, dtype=float)
    r2 = a[:, None] ** 2 + a[None, :] ** 2
    return int(np.sum((r2 > 0) & (r2 < radius * radius)))


def make_grid(lower, upper, cell_size: float, l0: float, radius: float, margin: float = 1.3) -> CellGrid:
    """A grid covering [lower, upper] with capacities sized for a lattice of spacing l0, times ``margin``.

    A run of three cells of one column (h × 3h) holds at most (⌊h/l0⌋ + 1)(⌊3h/l0⌋ + 1) lattice particles
    (40 at h = 3.1 l0); a particle of the lattice has N0 = ``lattice_count(radius / l0)`` neighbours within the
    radius (28 at 3.1 l0). Each capacity is ⌈margin × its lattice value⌉: on a spun-up dam break the measured
    maxima are 40 (run) and 31 = 1.11 N0 (list). A flow that exceeds a capacity is flagged (``cell_overflow``,
    ``list_overflow``) and the capacity grown, never silently truncated.
    """
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    shape = tuple(int(s) for s in np.maximum(np.ceil((upper - lower) / cell_size), 1))
    h = cell_size / l0 * (1 + 1e-12)
    cell_capacity = int(np.ceil(margin * (math.floor(h) + 1) * (math.floor(3 * h) + 1)))
    max_neighbors = max(1, int(np.ceil(margin * lattice_count(radius / l0 * (1 + 1e-12)))))
    return CellGrid((float(lower[0]), float(lower[1])), float(cell_size), shape, cell_capacity, max_neighbors)


class NeighborList(NamedTuple):
    """Dense neighbour list.

    Attributes:
        idx: (N, K) int32 neighbour indices, padded with N.
        count: (N,) number of neighbours found (may exceed K on overflow).
        cell_overflow: () bool, a run of three cells of one column held more particles than it has slots.
        list_overflow: () bool, a particle had more than K neighbours.
        max_cell_count: () int, the fullest run of three cells of one column (to size a grown capacity).
        max_count: () int, the largest neighbour count.
        cell_xy: ((N,), (N,)) int32 cell coordinates (ix, iy) of every particle, as ``cell_coords`` gives them
            (the multigrid preconditioner's aggregates reuse them).
    """

    idx: jax.Array
    count: jax.Array
    cell_overflow: jax.Array
    list_overflow: jax.Array
    max_cell_count: jax.Array
    max_count: jax.Array
    cell_xy: tuple[jax.Array, jax.Array] | None = None


def cell_coords(pos, grid: CellGrid):
    """Integer cell coordinates (ix, iy) of positions ``pos`` (2, N), clipped into the grid."""
    ix = jnp.floor((pos[0] - grid.origin[0]) / grid.cell_size).astype(jnp.int32)
    iy = jnp.floor((pos[1] - grid.origin[1]) / grid.cell_size).astype(jnp.int32)
    return jnp.clip(ix, 0, grid.shape[0] - 1), jnp.clip(iy, 0, grid.shape[1] - 1)


def inside(pos, grid: CellGrid):
    """(N,) bool: the position lies inside the grid's domain."""
    lo, hi = grid.origin, grid.upper
    return (pos[0] >= lo[0]) & (pos[0] < hi[0]) & (pos[1] >= lo[1]) & (pos[1] < hi[1])


def column_runs(cell_count, shape):
    """(nx, ny) particles in the run of cells (ix, iy − 1 .. iy + 1) (clipped to the grid) from per-cell counts."""
    c = cell_count.reshape(shape)
    pad = jnp.pad(c, ((0, 0), (1, 1)))
    return pad[:, :-2] + pad[:, 1:-1] + pad[:, 2:]


def kth_set_bit(x, q):
    """Position (0-63) of the q-th set bit (from 0, counting from the least significant) of the uint64 ``x``,
    for 0 ≤ q < popcount(x): the largest p with popcount(x mod 2^p) ≤ q, found by bisection on p."""
    p = jnp.zeros(jnp.shape(q), jnp.uint64)
    one = jnp.uint64(1)
    for step in (32, 16, 8, 4, 2, 1):
        mid = p + jnp.uint64(step)
        below = jax.lax.population_count(x & ((one << mid) - one)).astype(jnp.int32)
        p = jnp.where(below <= q, mid, p)
    return p.astype(jnp.int32)


def compact(ok, k: int):
    """(at, count): the positions of the first ``k`` True entries of the (C,) bool ``ok`` in order (C where fewer),
    and the number of True entries. Without a scatter and without a search over a prefix sum: ``ok`` is packed into
    64-bit words, slot s falls in the word w where the inclusive count of set bits first exceeds s, and its position
    in the word is the (s − count before w)-th set bit (``kth_set_bit``)."""
    c = ok.shape[0]
    n_words = -(-c // 64)
    bits = jnp.pad(ok, (0, 64 * n_words - c)).reshape(n_words, 64).astype(jnp.uint64)
    words = jnp.sum(bits << jnp.arange(64, dtype=jnp.uint64), axis=1)  # disjoint bits: the sum is the bitwise or
    counts = jax.lax.population_count(words).astype(jnp.int32)
    slot = jnp.arange(k, dtype=jnp.int32)
    word = jnp.zeros((k,), jnp.uint64)
    before = jnp.zeros((k,), jnp.int32)
    base = jnp.zeros((k,), jnp.int32)
    total = jnp.int32(0)
    for w in range(n_words):  # select the word of each slot (a handful of words: no gather)
        here = slot >= total
        word = jnp.where(here, words[w], word)
        before = jnp.where(here, total, before)
        base = jnp.where(here, 64 * w, base)
        total = total + counts[w]
    at = base + kth_set_bit(word, slot - before)
    return jnp.where(slot < total, at, c), total


def build(pos, active, grid: CellGrid, radius: float, batch_size: int = 4096) -> NeighborList:
    """All pairs i ≠ j of active particles with |r_j − r_i| < radius.

    Args:
        pos: (2, N) positions (the gradient is stopped: indices are integers).
        active: (N,) bool; inactive particles neither have nor are neighbours.
        grid: the cell grid; ``grid.cell_size`` must be ≥ ``radius``.
        radius: search radius [m].

    The row of particle i lists its neighbours in candidate order: columns ix − 1, ix, ix + 1, and within a column
    by cell and by the (stable) sort order.
    """
    if grid.cell_size < radius * (1 - 1e-12):
        raise ValueError(f"cell size {grid.cell_size} is smaller than the search radius {radius}")
    pos = jax.lax.stop_gradient(pos)
    n = pos.shape[1]
    nx, ny = grid.shape
    ix, iy = cell_coords(pos, grid)
    cell = jnp.where(active, ix * ny + iy, grid.n_cells)
    order = jnp.argsort(cell).astype(jnp.int32)
    sorted_cell = cell[order]
    cells = jnp.arange(grid.n_cells + 1, dtype=jnp.int32)
    start = jnp.searchsorted(sorted_cell, cells, side="left").astype(jnp.int32)
    stop = jnp.searchsorted(sorted_cell, cells, side="right").astype(jnp.int32)
    max_cell_count = jnp.max(column_runs((stop - start)[: grid.n_cells], grid.shape))

    s_cap, k_cap = grid.cell_capacity, grid.max_neighbors
    columns = jnp.array([-1, 0, 1], dtype=jnp.int32)
    # each run is read through whole 64-bit words of slots (those past its capacity masked off), so that the
    # candidates of a run pack into its own words without re-indexing (docs/benchmarks.md, "Small steps")
    slots = jnp.arange(64 * -(-s_cap // 64), dtype=jnp.int32)
    # candidates are read from the sorted coordinates: each run is contiguous in memory
    sx, sy = pos[0, order], pos[1, order]
    rank = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))  # sorted position of each particle
    r2max = radius * radius
    n_cand = 3 * slots.shape[0]

    def one(i):
        cx = ix[i] + columns
        valid_col = (cx >= 0) & (cx < nx)
        cx = jnp.clip(cx, 0, nx - 1)
        lo = start[cx * ny + jnp.maximum(iy[i] - 1, 0)]
        hi = stop[cx * ny + jnp.minimum(iy[i] + 1, ny - 1)]
        first = lo[:, None] + slots[None, :]  # (3, S) positions in the sorted order
        valid = valid_col[:, None] & (first < hi[:, None]) & (slots < s_cap)[None, :]
        s = jnp.clip(first, 0, n - 1)
        dx = sx[s] - pos[0, i]
        dy = sy[s] - pos[1, i]
        ok = (valid & (s != rank[i]) & (dx * dx + dy * dy < r2max) & active[i]).reshape(-1)
        at, count = compact(ok, k_cap)
        # only the listed candidates are mapped back to particle indices
        row = jnp.where(at < n_cand, order[s.reshape(-1)[jnp.minimum(at, n_cand - 1)]], n)
        return row.astype(jnp.int32), count

    # at least two equal batches: a one-batch map is inlined, and XLA then fuses the bit arithmetic that makes an
    # index into every (N, K) consumer of the list and recomputes it there (docs/benchmarks.md, "Small steps")
    batches = max(-(-n // batch_size), min(2, n))
    idx, count = jax.lax.map(one, jnp.arange(n, dtype=jnp.int32), batch_size=-(-n // batches))
    max_count = jnp.max(count)
    return NeighborList(
        idx=idx,
        count=count,
        cell_overflow=max_cell_count > s_cap,
        list_overflow=max_count > k_cap,
        max_cell_count=max_cell_count,
        max_count=max_count,
        cell_xy=(ix, iy),
    )


def brute_force(pos: np.ndarray, active: np.ndarray, radius: float) -> list[set[int]]:
    """Reference neighbour sets by direct O(N²) distance test (NumPy, for tests)."""
    pos = np.asarray(pos)
    d2 = (pos[0][:, None] - pos[0][None, :]) ** 2 + (pos[1][:, None] - pos[1][None, :]) ** 2
    ok = (d2 < radius * radius) & active[:, None] & active[None, :]
    np.fill_diagonal(ok, False)
    return [set(np.nonzero(row)[0].tolist()) for row in ok]
