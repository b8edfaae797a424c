"""MPS weight function and the reference constants of the initial lattice.

The weight is w(r) = re/r − 1 for 0 < r < re and 0 otherwise (Koshizuka & Oka 1996). The self term is excluded.
The reference number density n0 = Σ_j w(|r_j|), the standard-Laplacian constant λ = Σ_j r_j² w_j / Σ_j w_j and the
lattice neighbour count N0 are summed over a square lattice of spacing l0 around an interior particle
(re = 2.1 l0: n0 = 6.5397, λ = 1.3884 l0²; re = 3.1 l0: n0 = 18.9764, λ = 2.4485 l0²).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np


def weight(r, re):
    """w(r) = re/r − 1 for 0 < r < re, else 0. ``r`` must already be guarded away from 0 where invalid."""
    return jnp.where(r < re, re / r - 1.0, 0.0)


def _lattice_offsets(re: float, dim: int) -> np.ndarray:
    """Offsets (in units of l0) of the square/cubic lattice points with 0 < |offset| < re."""
    m = int(np.ceil(re)) + 1
    axes = [np.arange(-m, m + 1)] * dim
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim).astype(float)
    r = np.linalg.norm(grid, axis=1)
    return grid[(r > 0) & (r < re)]


@dataclass(frozen=True)
class LatticeConstants:
    """Reference values for one radius, in units where l0 = 1 (multiply λ by l0² for SI).

    Attributes:
        re: radius in units of l0.
        n0: Σ w over the lattice neighbours.
        lam: λ / l0² of the standard Laplacian.
        count: number of neighbours N0.
        hl_sum: Σ (5 − d) re / r³ · r² over the lattice neighbours (HL normalisation).
    """

    re: float
    n0: float
    lam: float
    count: int
    hl_sum: float


def lattice_constants(re: float, dim: int = 2) -> LatticeConstants:
    """n0, λ, N0 and the HL moment for radius ``re`` (units of l0) on the square lattice."""
    off = _lattice_offsets(re, dim)
    r = np.linalg.norm(off, axis=1)
    w = re / r - 1.0
    n0 = float(w.sum())
    lam = float((r**2 * w).sum() / w.sum())
    hl_sum = float(((5 - dim) * re / r**3 * r**2).sum())
    return LatticeConstants(re=re, n0=n0, lam=lam, count=len(r), hl_sum=hl_sum)


def hl_lattice_scale(re: float, dim: int = 2) -> float:
    """Factor s that makes the HL Laplacian s (1/n0) Σ φ_ij (5 − d) re/r³ exact for φ = |r|² on the lattice.

    ∇²|r|² = 2d, so s = 2d n0 / Σ_j (5 − d) re / r_j. In 2D the published coefficient over-weights the Laplacian:
    by 3/2 in the continuum limit, and on the square lattice by 1.857 at re = 3.1 l0 (s = 0.5386) and 2.126 at
    re = 2.1 l0; the lattice ratio tends to 3/2 only slowly (1.576 at re = 10 l0).
    """
    c = lattice_constants(re, dim)
    return 2.0 * dim * c.n0 / c.hl_sum


def hs_lattice_scale(re: float, dim: int = 2) -> float:
    """Factor s that makes the HS divergence −(s/n0) Σ_j (re/r³)(r_ij · u_ij) exact for linear u on the lattice.

    For u = G r, Σ_j (re/r³)(r_ij · G r_ij) = (∇·u / d) Σ_j re/r_j, so s = d n0 / Σ_j re / r_j. Without it the
    number density over-states a volumetric strain: a uniform compression ε changes n by ε Σ re/r, i.e. by
    1.238 × the area strain at re = 3.1 l0 in 2D (s = 0.808). Incompressible flow hardly notices (the source is
    driven to zero), but a compressible phase would be 1.238 times too stiff.
    """
    off = _lattice_offsets(re, dim)
    r = np.linalg.norm(off, axis=1)
    c = lattice_constants(re, dim)
    return dim * c.n0 / float((re / r).sum())
