"""Cell-grid neighbour search with a fixed-width neighbour list.

Particles are binned into square cells of side ``cell_size`` (≥ the largest operator radius) over a fixed domain.
Each cell holds at most ``cell_capacity`` particles (slots); the candidates of particle i are the slots of the
3 × 3 cells around it, filtered by distance and compacted into a dense ``(N, max_neighbors)`` index array with
sentinel ``N``. Both capacities have static sizes, so every step has static shapes; an overflow of either is
*detected and returned*, never silently dropped: the time loop then grows the capacity and redoes the chunk.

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
    """A static cell grid: lower corner ``origin``, cell side ``cell_size``, ``shape`` = (nx, ny) cells."""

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
        """The capacities after an overflow: 25 % above the fullest cell and the longest list seen, and at least
        4 more slots in whichever overflowed (never smaller than now)."""
        cells = max(self.cell_capacity, int(math.ceil(1.25 * int(max_cell_count))))
        width = max(self.max_neighbors, int(math.ceil(1.25 * int(max_count))))
        if cell_overflow:
            cells = max(cells, self.cell_capacity + 4)
        if list_overflow:
            width = max(width, self.max_neighbors + 4)
        return self.with_capacity(cells, width)


def make_grid(lower, upper, cell_size: float, l0: float, radius: float, margin: float = 1.6) -> CellGrid:
    """A grid covering [lower, upper] with capacities sized for a lattice of spacing l0, times ``margin``.

    A cell of side h holds about (h/l0)² lattice particles; a disc of radius re holds about π re²/l0².
    """
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    shape = tuple(int(s) for s in np.maximum(np.ceil((upper - lower) / cell_size), 1))
    cell_capacity = int(np.ceil(margin * (cell_size / l0 + 1) ** 2))
    max_neighbors = int(np.ceil(margin * np.pi * (radius / l0) ** 2))
    return CellGrid((float(lower[0]), float(lower[1])), float(cell_size), shape, cell_capacity, max_neighbors)


class NeighborList(NamedTuple):
    """Dense neighbour list.

    Attributes:
        idx: (N, K) int32 neighbour indices, padded with N.
        count: (N,) number of neighbours found (may exceed K on overflow).
        cell_overflow: () bool, a cell held more particles than it has slots.
        list_overflow: () bool, a particle had more than K neighbours.
        max_cell_count: () int, the fullest cell (to size a grown capacity).
        max_count: () int, the largest neighbour count.
    """

    idx: jax.Array
    count: jax.Array
    cell_overflow: jax.Array
    list_overflow: jax.Array
    max_cell_count: jax.Array
    max_count: jax.Array


def cell_coords(pos, grid: CellGrid):
    """Integer cell coordinates (ix, iy) of positions ``pos`` (2, N), clipped into the grid."""
    ix = jnp.floor((pos[0] - grid.origin[0]) / grid.cell_size).astype(jnp.int32)
    iy = jnp.floor((pos[1] - grid.origin[1]) / grid.cell_size).astype(jnp.int32)
    return jnp.clip(ix, 0, grid.shape[0] - 1), jnp.clip(iy, 0, grid.shape[1] - 1)


def inside(pos, grid: CellGrid):
    """(N,) bool: the position lies inside the grid's domain."""
    lo, hi = grid.origin, grid.upper
    return (pos[0] >= lo[0]) & (pos[0] < hi[0]) & (pos[1] >= lo[1]) & (pos[1] < hi[1])


def build(pos, active, grid: CellGrid, radius: float, batch_size: int = 4096) -> NeighborList:
    """All pairs i ≠ j of active particles with |r_j − r_i| < radius.

    Args:
        pos: (2, N) positions (the gradient is stopped: indices are integers).
        active: (N,) bool; inactive particles neither have nor are neighbours.
        grid: the cell grid; ``grid.cell_size`` must be ≥ ``radius``.
        radius: search radius [m].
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
    cell_count = (stop - start)[: grid.n_cells]
    max_cell_count = jnp.max(cell_count)

    s_cap, k_cap = grid.cell_capacity, grid.max_neighbors
    offsets = jnp.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=jnp.int32)
    slots = jnp.arange(s_cap, dtype=jnp.int32)
    r2max = radius * radius

    def one(i):
        cx = ix[i] + offsets[:, 0]
        cy = iy[i] + offsets[:, 1]
        valid_cell = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
        c = jnp.where(valid_cell, cx * ny + cy, grid.n_cells)
        first = start[c][:, None] + slots[None, :]  # (9, S)
        valid = valid_cell[:, None] & (slots[None, :] < (stop[c] - start[c])[:, None])
        j = order[jnp.clip(first, 0, n - 1)]
        dx = pos[0, j] - pos[0, i]
        dy = pos[1, j] - pos[1, i]
        ok = (valid & (j != i) & (dx * dx + dy * dy < r2max) & active[i]).reshape(-1)
        j = j.reshape(-1)
        slot = jnp.cumsum(ok) - 1
        target = jnp.where(ok & (slot < k_cap), slot, k_cap)
        row = jnp.full((k_cap + 1,), n, dtype=jnp.int32).at[target].set(j, mode="drop")
        return row[:k_cap], jnp.sum(ok).astype(jnp.int32)

    idx, count = jax.lax.map(one, jnp.arange(n, dtype=jnp.int32), batch_size=min(batch_size, n))
    max_count = jnp.max(count)
    return NeighborList(
        idx=idx,
        count=count,
        cell_overflow=max_cell_count > s_cap,
        list_overflow=max_count > k_cap,
        max_cell_count=max_cell_count,
        max_count=max_count,
    )


def brute_force(pos: np.ndarray, active: np.ndarray, radius: float) -> list[set[int]]:
    """Reference neighbour sets by direct O(N²) distance test (NumPy, for tests)."""
    pos = np.asarray(pos)
    d2 = (pos[0][:, None] - pos[0][None, :]) ** 2 + (pos[1][:, None] - pos[1][None, :]) ** 2
    ok = (d2 < radius * radius) & active[:, None] & active[None, :]
    np.fill_diagonal(ok, False)
    return [set(np.nonzero(row)[0].tolist()) for row in ok]
