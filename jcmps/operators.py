"""MPS particle operators as pure functions over a dense neighbour list.

Notation: r_ij = r_j − r_i, r = |r_ij|, φ_ij = φ_j − φ_i, d = 2, w = re/r − 1 (0 < r < re).
Every operator takes ``Pairs`` (the neighbour geometry of one step) and a radius ``re`` in metres; neighbours
beyond ``re`` are masked out, so one list built at the largest radius serves all operators. ``include`` masks
select which neighbour kinds a sum runs over (e.g. the PPE Laplacian skips dummy particles).

``Pairs`` may cover every particle (row k is particle k) or a block of rows (``Pairs.i`` names the particle of each
row). Per-particle arguments (φ, masks, C_i) are always whole (N,) arrays; results are per row. ``map_rows``
evaluates a function of the pairs block by block: on CPU, XLA writes every (N, K) intermediate of a whole-array
pair sum to memory (it does not fuse an elementwise producer into a row reduction), so a step with ~40 such passes
is bound by memory traffic; on blocks of a few thousand rows the intermediates stay in cache.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


DIM = 2


class Pairs(NamedTuple):
    """Geometry of every (i, j) entry of the neighbour list.

    Attributes:
        j: (N, K) neighbour index (sentinel entries clipped to 0; use ``valid``).
        valid: (N, K) the entry is a real neighbour.
        dx, dy: (N, K) components of r_ij = r_j − r_i.
        r: (N, K) |r_ij|, 1 where invalid (so 1/r is finite and gradients stay finite).
        i: (N,) the particle of each row, or None when row k is particle k (the whole list).
        inv_r: (N, K) 1/r, computed once: the operators multiply by it (w = re·(1/r) − 1, e = r_ij·(1/r),
            re/r³ = re·(1/r)³) instead of dividing by r in every pair sum (a difference of rounding only).
    """

    j: jax.Array
    valid: jax.Array
    dx: jax.Array
    dy: jax.Array
    r: jax.Array
    i: jax.Array | None = None
    inv_r: jax.Array | None = None


def rows(pairs: Pairs, phi):
    """φ_i of every row of ``pairs``: ``phi`` itself for the whole list, ``phi[pairs.i]`` for a block of rows."""
    return phi if pairs.i is None else phi[pairs.i]


def pair_geometry(pos, idx, i=None) -> Pairs:
    """Differentiable pair geometry from positions (2, N) and neighbour indices with sentinel N: ``idx`` is the
    whole (N, K) list, or the rows of particles ``i`` (B,) of it."""
    n = pos.shape[1]
    valid = idx < n
    j = jnp.where(valid, idx, 0)
    xi, yi = (pos[0], pos[1]) if i is None else (pos[0][i], pos[1][i])
    dx = jnp.where(valid, pos[0][j] - xi[:, None], 0.0)
    dy = jnp.where(valid, pos[1][j] - yi[:, None], 0.0)
    r2 = dx * dx + dy * dy
    # Double `where`: the sqrt never sees 0, so d r / d pos is finite on padded entries.
    safe = valid & (r2 > 0)
    r = jnp.where(safe, jnp.sqrt(jnp.where(safe, r2, 1.0)), 1.0)
    return Pairs(j=j, valid=safe, dx=dx, dy=dy, r=r, i=i, inv_r=1.0 / r)


ROW_BLOCK = 2048  # rows per block of ``map_rows``


def map_rows(fn, pos, idx, block: int = ROW_BLOCK, rows: tuple[tuple[int, int], ...] = ()):
    """``fn(pairs)`` evaluated on blocks of ``block`` rows of the neighbour list and joined: the same values as
    ``fn(pair_geometry(pos, idx))`` for a ``fn`` whose results are per row (leading axis N), up to rounding.

    ``rows``: the particles whose rows are evaluated, as ranges [start, stop) (``Model.pair_rows``: every particle
    but the dummies); the others' results are 0. Empty: every row.

    ``fn`` returns a pytree of arrays whose leading axis is the block's rows. The rows are cut into the fewest
    blocks of at most ``block`` rows, but at least two, of equal size ⌈N/blocks⌉, the last padded with sentinel
    rows (of the last row's particle, no neighbours), whose results are dropped. Equal blocks: 2 162 rows make
    2 × 1 081, not 2 × 2 048, which nearly doubled the work. At least two: XLA inlines a one-block map into the
    whole-array form, which took twice the time (docs/benchmarks.md, "Small steps").
    """
    n, k = idx.shape
    which = None
    if rows:
        which = np.concatenate([np.arange(a, b, dtype=np.int32) for a, b in rows])
    m = n if which is None else len(which)
    nb = max(-(-m // block), min(2, m))
    b = -(-m // nb)
    pad = nb * b - m
    if which is None:
        idx_p = jnp.pad(idx, ((0, pad), (0, 0)), constant_values=n).reshape(nb, b, k)
        rows_p = jnp.minimum(jnp.arange(nb * b, dtype=idx.dtype), n - 1).reshape(nb, b)
    else:
        rows_p = jnp.asarray(np.concatenate([which, np.full(pad, which[-1], np.int32)]).reshape(nb, b))
        which = jnp.asarray(which)
        idx_p = jnp.pad(idx[which], ((0, pad), (0, 0)), constant_values=n).reshape(nb, b, k)
    out = jax.lax.map(lambda a: fn(pair_geometry(pos, a[1], a[0])), (rows_p, idx_p))

    def joined(x):
        x = x.reshape((nb * b,) + x.shape[2:])[:m]
        return x if which is None else jnp.zeros((n,) + x.shape[1:], x.dtype).at[which].set(x)

    return jax.tree.map(joined, out)


def within(pairs: Pairs, re: float, include=None):
    """(N, K) mask: real neighbours closer than ``re`` whose kind is in ``include`` ((N,) bool, per particle)."""
    m = pairs.valid & (pairs.r < re)
    if include is not None:
        m = m & include[pairs.j]
    return m


def pair_weights(pairs: Pairs, re: float, include=None):
    """w_ij = re/r − 1 on ``within(pairs, re, include)``, else 0 (``jcmps.kernels.weight``, evaluated as
    re·(1/r) − 1)."""
    return jnp.where(within(pairs, re, include), (re * pairs.inv_r - 1.0), 0.0)


def number_density(pairs: Pairs, re: float, include=None):
    """n_i = Σ_j w(r_ij)."""
    return jnp.sum(pair_weights(pairs, re, include), axis=1)


def neighbor_count(pairs: Pairs, re: float, include=None):
    """Number of neighbours within ``re``."""
    return jnp.sum(within(pairs, re, include), axis=1)


def dndt_hs(pairs: Pairs, vel, re: float, include=None, pair_mask=None):
    """HS source: (Dn/Dt)_i = −Σ_j (re / r³)(r_ij · u_ij), the exact time derivative of n_i = Σ_j w(r_ij).

    The sum runs over ``within(pairs, re, include)``, or over ``pair_mask`` (N, K) where a row's neighbours depend
    on the row (``jcmps.multiphase.phase_source_terms``)."""
    m = within(pairs, re, include) if pair_mask is None else pair_mask
    du = jnp.where(m, vel[0][pairs.j] - rows(pairs, vel[0])[:, None], 0.0)
    dv = jnp.where(m, vel[1][pairs.j] - rows(pairs, vel[1])[:, None], 0.0)
    rdotu = pairs.dx * du + pairs.dy * dv
    return -jnp.sum(jnp.where(m, re * pairs.inv_r**3 * rdotu, 0.0), axis=1)


def laplacian_standard(phi, pairs: Pairs, re: float, n0: float, lam: float, include=None):
    """⟨∇²φ⟩_i = (2d / (λ n0)) Σ_j φ_ij w_ij  (λ in m²)."""
    w = pair_weights(pairs, re, include)
    return (2 * DIM / (lam * n0)) * jnp.sum(w * (phi[pairs.j] - rows(pairs, phi)[:, None]), axis=1)


def hl_weights(pairs: Pairs, re: float, n0: float, scale: float, include=None):
    """HL coefficients (scale / n0)(5 − d) re / r³ on the masked pairs."""
    m = within(pairs, re, include)
    return jnp.where(m, (scale / n0) * (5 - DIM) * re * pairs.inv_r**3, 0.0)


def laplacian_hl(phi, pairs: Pairs, re: float, n0: float, scale: float = 1.0, include=None):
    """⟨∇²φ⟩_i = (s / n0) Σ_j φ_ij (5 − d) re / r_ij³ (Khayyer & Gotoh 2010; s = 1 is the published form)."""
    a = hl_weights(pairs, re, n0, scale, include)
    return jnp.sum(a * (phi[pairs.j] - rows(pairs, phi)[:, None]), axis=1)


def gc_matrix(pairs: Pairs, re: float, n0: float, include=None, det_min: float = 0.3):
    """Gradient-correction matrix C_i = [(1/n0) Σ_j w_ij r_ij ⊗ r_ij / r²]⁻¹ (Khayyer & Gotoh 2011).

    Returns (C, ok): C as (N, 2, 2) and a mask of particles whose moment matrix is well conditioned
    (det ≥ det_min / d², d² being 1/det on a full lattice). Elsewhere C = d I, the uncorrected gradient.
    """
    w = pair_weights(pairs, re, include) / n0
    ex, ey = pairs.dx * pairs.inv_r, pairs.dy * pairs.inv_r
    mxx = jnp.sum(w * ex * ex, axis=1)
    mxy = jnp.sum(w * ex * ey, axis=1)
    myy = jnp.sum(w * ey * ey, axis=1)
    det = mxx * myy - mxy * mxy
    ok = det > det_min / DIM**2
    safe_det = jnp.where(ok, det, 1.0)
    cxx = jnp.where(ok, myy / safe_det, DIM)
    cyy = jnp.where(ok, mxx / safe_det, DIM)
    cxy = jnp.where(ok, -mxy / safe_det, 0.0)
    c = jnp.stack([jnp.stack([cxx, cxy], -1), jnp.stack([cxy, cyy], -1)], -2)
    return c, ok


def neighborhood_min(phi, pairs: Pairs, re: float, include=None):
    """φ̂_i = min(φ_i, min_j φ_j) over the neighbours within ``re``."""
    m = within(pairs, re, include)
    return jnp.minimum(rows(pairs, phi), jnp.min(jnp.where(m, phi[pairs.j], jnp.inf), axis=1))


def gradient(phi, pairs: Pairs, re: float, n0: float, form: str = "symmetric", include=None, corr=None,
             pair_scale=None):
    """Particle gradient ⟨∇φ⟩_i (or ⟨s ∇φ⟩_i with a per-pair factor s_ij = ``pair_scale``, e.g. 2/(ρ_i + ρ_j)).

    Uncorrected: (d/n0) Σ_j Φ_ij r_ij w_ij / r², corrected (GC): (1/n0) Σ_j Φ_ij w_ij C_i r_ij / r², with
        ``form="standard"``:   Φ_ij = φ_j − φ̂_i          (Koshizuka et al. 1998; repulsive)
        ``form="symmetric"``:  Φ_ij = φ_i + φ_j          (antisymmetric pair force: conserves momentum)
        ``form="difference"``: Φ_ij = φ_j − φ_i          (exact for linear φ with GC)
        ``form="cmps"``:       Φ_ij = (φ_i + φ_j) − (φ̂_i + φ̂_j)  (the CMPS form as usually written)
        ``form="offset"``:     Φ_ij = φ_i − φ̂_i          (the repulsive part: standard = difference + offset)

    Note on ``"cmps"``: with φ̂ the per-particle neighbourhood minimum, φ_k − φ̂_k is the same constant for every
    particle of a linear field, so Σ_j Φ_ij r_ij w_ij / r² vanishes on any symmetric stencil: this form returns a
    zero gradient for a hydrostatic pressure (tests/test_operators.py shows it). It is kept only to make that
    visible; ``"symmetric"`` is the momentum-conserving form jcmps uses.
    Returns (2, N) (N: the rows of ``pairs``); ``corr`` is per particle, (N, 2, 2) over all particles.
    """
    m = within(pairs, re, include)
    phij = phi[pairs.j]
    phii = rows(pairs, phi)
    if form == "difference":
        big = phij - phii[:, None]
    elif form == "symmetric":
        big = phij + phii[:, None]
    else:
        hat = neighborhood_min(phi, pairs, re, include)
        if form == "standard":
            big = phij - hat[:, None]
        elif form == "cmps":
            if pairs.i is not None:
                raise ValueError('gradient form "cmps" needs the whole pair list (it reads φ̂ of the neighbours)')
            big = (phii[:, None] + phij) - (hat[:, None] + hat[pairs.j])
        elif form == "offset":
            big = jnp.broadcast_to((phii - hat)[:, None], phij.shape)
        else:
            raise ValueError(f"unknown gradient form {form!r}")
    w = jnp.where(m, (re * pairs.inv_r - 1.0), 0.0)
    f = big * w * pairs.inv_r**2
    if pair_scale is not None:
        f = f * pair_scale
    gx = jnp.sum(f * pairs.dx, axis=1) / n0
    gy = jnp.sum(f * pairs.dy, axis=1) / n0
    return apply_correction(gx, gy, None if corr is None else rows(pairs, corr))


def apply_correction(gx, gy, corr):
    """(2, rows): C_i (g_x, g_y)_i with ``corr`` the per-row GC matrix C (rows, 2, 2), or d (g_x, g_y)_i, the
    uncorrected gradient, where ``corr`` is None."""
    if corr is None:
        return jnp.stack([DIM * gx, DIM * gy])
    return jnp.stack([corr[:, 0, 0] * gx + corr[:, 0, 1] * gy, corr[:, 1, 0] * gx + corr[:, 1, 1] * gy])


def asymmetry_vector(pairs: Pairs, re: float, n0: float = 1.0, include=None):
    """A_i = (1/n0) Σ_j w_ij r_ij / r over the neighbours in ``include``, as (A_x, A_y)."""
    w = pair_weights(pairs, re, include) / n0
    return jnp.sum(w * pairs.dx * pairs.inv_r, axis=1), jnp.sum(w * pairs.dy * pairs.inv_r, axis=1)


def asymmetry(pairs: Pairs, re: float, n0: float, include=None):
    """|A_i| (``asymmetry_vector``): zero for a full, symmetric neighbourhood; large at a free surface."""
    ax, ay = asymmetry_vector(pairs, re, n0, include)
    return jnp.sqrt(ax * ax + ay * ay)


def outward_normal(pairs: Pairs, re: float, include=None):
    """The outward normal n̂_i = −A_i/|A_i| of ``asymmetry_vector`` (0 where A_i = 0) and |A_i|, with n0 = 1."""
    ax, ay = asymmetry_vector(pairs, re, 1.0, include)
    size = jnp.sqrt(ax * ax + ay * ay)
    safe = jnp.where(size > 0, size, 1.0)
    return -ax / safe, -ay / safe, size
