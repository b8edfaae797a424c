"""Exact projection (``scheme.projection = "exact"``): a PPE built from the source's own divergence.

The standard PPE pairs the HS source (a divergence D) with the HL Laplacian and an independent gradient, which are
not adjoint: the projected velocity keeps a divergence D u^{k+1} ≠ target where the stencil or the density is not
uniform (the liquid–gas interface). Here the gradient is the negative adjoint of the divergence,

    (D u)_i  = Σ_j m_ij c_ij · (u_j − u_i),                c_ij = (s/n0)(re/r³) r_ij     (the HS divergence)
    (G p)_k  = −(D^T p)_k / M = (1/M) Σ_j (m_jk p_j + m_kj p_k) c_kj                (a symmetric pair form)

with m_ij the row's neighbour mask (within re_ppe, active, and with ``interface_source = "phase"`` no gas
neighbour at a liquid row; m_jk the mask of the reverse pair, read at row k from the particles' kinds), s the HS
normalisation and M = s / s_lattice the particle volume relative to the lattice (M = 1 with the lattice
normalisation, where G is exact for linear p on the lattice). The projection

    u^{k+1} = u* − Δt W G p,     W_k = 1/(ρ̃_k M) on fluid particles, 0 on wall/dummy (prescribed velocity)

turns the discrete continuity κ(p − p^k)/Δt = −D u^{k+1} + ECS into

    A p = D W D^T p + κ p/Δt² = S/Δt + κ p^k/Δt²,     S = −D u* + ECS   (the same right-hand side as before),

symmetric positive semi-definite by construction (p^T D W D^T p = Σ_k W_k |D^T p|_k² ≥ 0), and after a solve to
tolerance D u^{k+1} equals its target at every unknown row. A is a two-ring stencil; it is applied matrix-free
with two passes over the pair list: v = W G p (a gather of p), then −D v (a gather of v). Rows are the PPE
unknowns (fluid and wall, not free surface); Dirichlet rows and dummy particles carry p = 0, which eliminates them
symmetrically. The diagonal is exact: A_ii = Σ_j W_j |m_ij c_ij|² + W_i |Σ_j m_ij c_ij|² + κ_i/Δt².

On a regular lattice the symmetric form has the odd–even (checkerboard) mode in the null space of D^T: only the
κ/Δt² diagonal and the boundary rows determine it. That mode does not move the velocity.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import operators as ops


class ExactOperator(NamedTuple):
    """Pair coefficients of D and D^T on one neighbour list.

    Attributes:
        j: (N, K) neighbour indices.
        cx, cy: (N, K) m_ij c_ij (forward pairs: row i's divergence).
        rx, ry: (N, K) m_ji c_ij (the reverse pair's mask: what row j's divergence takes from u_i).
        sx, sy: (N,) Σ_j m_ij c_ij (the row's own velocity coefficient, with a minus sign).
        w: (N,) W_k = 1/(ρ_k M) on particles whose velocity is projected, 0 elsewhere.
        carrier: (N,) int32 or None: with dummy particles carrying their wall particle's pressure, the particle
            whose pressure each one carries (itself for every other particle); None: dummies carry none.
        balance: (2, N) or None: b_k added to the row's own velocity coefficient (``balanced``): D_b u = D u + b·u,
            and then M G_b p = −D_b^T p = M G p − b p.
    """

    j: jax.Array
    cx: jax.Array
    cy: jax.Array
    rx: jax.Array
    ry: jax.Array
    sx: jax.Array
    sy: jax.Array
    w: jax.Array
    carrier: jax.Array | None = None
    balance: jax.Array | None = None


def extend(op: ExactOperator, p):
    """E p: every particle's pressure, a dummy particle's being its wall particle's (p itself without carriers)."""
    return p if op.carrier is None else p[op.carrier]


def gather_rows(op: ExactOperator, r):
    """E^T r: a wall row collects the rows of the dummy particles that carry its pressure (r itself without)."""
    if op.carrier is None:
        return r
    n = r.shape[0]
    own = op.carrier == jnp.arange(n)
    return jnp.where(own, r, 0.0) + jax.ops.segment_sum(jnp.where(own, 0.0, r), op.carrier, num_segments=n)


def pair_masks(pairs: ops.Pairs, re: float, active, gas=None, liquid=None):
    """(m_ij, m_ji) on the list entries (i, j): within re and both active; with ``gas``/``liquid`` given, a liquid
    row takes no gas neighbour (the phase-consistent source)."""
    base = ops.within(pairs, re, active) & active[:, None]
    if gas is None:
        return base, base
    fwd = base & ~(liquid[:, None] & gas[pairs.j])
    rev = base & ~(liquid[pairs.j] & gas[:, None])
    return fwd, rev


def build(pairs: ops.Pairs, re: float, n0: float, scale: float, volume: float, fwd, rev, rho, projected,
          carrier=None) -> ExactOperator:
    """The operator for HS normalisation ``scale`` (s), relative volume ``volume`` (M), masks ``fwd``/``rev``
    (``pair_masks``), density ``rho`` (N,), the particles whose velocity is projected (``projected``) and the
    optional ``carrier`` map of dummy particles (see ``ExactOperator``)."""
    c = (scale / n0) * re / pairs.r**3
    cx, cy = c * pairs.dx, c * pairs.dy
    fx, fy = jnp.where(fwd, cx, 0.0), jnp.where(fwd, cy, 0.0)
    w = jnp.where(projected, 1.0 / (rho * volume), 0.0)
    return ExactOperator(j=pairs.j, cx=fx, cy=fy, rx=jnp.where(rev, cx, 0.0), ry=jnp.where(rev, cy, 0.0),
                         sx=jnp.sum(fx, axis=1), sy=jnp.sum(fy, axis=1), w=w, carrier=carrier)


def balanced(op: ExactOperator, rows) -> ExactOperator:
    """The operator with D_b = D + diag(b) whose column sums vanish on ``rows`` (N,) bool (``"exact_sum"``: every
    row; ``"exact_sum_gas"``: the gas rows).

    The column sum of D at k is −(t_k + s_k), t_k = Σ_j m_jk c_kj (s_k = Σ_j m_kj c_kj; t = s with symmetric masks).
    With b_k = t_k + s_k on ``rows``, D_b^T applied to a uniform pressure is zero there on any stencil, and the
    projection's gradient is the difference form with the reverse mask, M G_b p = Σ_j m_jk c_kj (p_j − p_k). The
    divergence becomes D_b u = Σ_j m_ij c_ij·u_j + (t_i + s_i − s_i)·u_i, with symmetric masks the sum form
    Σ_j c_ij·(u_j + u_i): the divergence of n u rather than the Lagrangian rate of n, so a uniform translation
    reads as compression where Σ_j c_ij ≠ 0 (off the lattice, next to a free surface). Keeping the balance off the
    liquid rows keeps their constraint invariant; the force it leaves there is divided by ρ_l."""
    t = jnp.stack([jnp.sum(op.rx, axis=1), jnp.sum(op.ry, axis=1)])
    s = jnp.stack([op.sx, op.sy])
    return op._replace(balance=jnp.where(rows, t + s, 0.0))


def divergence(op: ExactOperator, u):
    """(D u)_i = Σ_j m_ij c_ij · (u_j − u_i) (+ b_i·u_i with a balance), (N,) from u (2, N)."""
    d = jnp.sum(op.cx * u[0][op.j] + op.cy * u[1][op.j], axis=1) - op.sx * u[0] - op.sy * u[1]
    return d if op.balance is None else d + op.balance[0] * u[0] + op.balance[1] * u[1]


def gradient(op: ExactOperator, p):
    """M (G p)_k = −(D^T p)_k = Σ_j (m_jk p_j + m_kj p_k) c_kj (− b_k p_k with a balance), (2, N) (divide by M, or
    use W, for G p)."""
    pj = p[op.j]
    g = jnp.stack([jnp.sum(op.rx * pj, axis=1) + op.sx * p, jnp.sum(op.ry * pj, axis=1) + op.sy * p])
    return g if op.balance is None else g - op.balance * p


def gradient_difference(op: ExactOperator, p):
    """M (G_d p)_k = Σ_j (m_jk p_j − m_kj p_k) c_kj = M G p − 2 p_k Σ_j m_kj c_kj: the difference form, zero for a
    uniform p on any stencil with symmetric masks (m_jk = m_kj; not at a liquid row that leaves out its gas
    neighbours), but not −D^T (``"exact_difference"``)."""
    g = gradient(op, p)
    return jnp.stack([g[0] - 2.0 * op.sx * p, g[1] - 2.0 * op.sy * p])


def apply_difference(op: ExactOperator, p, kappa_dt2):
    """A_d p = −E^T D(W M G_d E p) + κ p/Δt²: the PPE whose projection u* − Δt W M G_d E p meets the same divergence
    target; not symmetric (solved by GMRES)."""
    v = op.w * gradient_difference(op, extend(op, p))
    return kappa_dt2 * p - gather_rows(op, divergence(op, v))


def apply(op: ExactOperator, p, kappa_dt2):
    """A p = E^T D W D^T E p + κ p/Δt² (p zero off the unknown rows; E the identity without carriers)."""
    v = op.w * gradient(op, extend(op, p))
    return kappa_dt2 * p - gather_rows(op, divergence(op, v))


def diagonal(op: ExactOperator, kappa_dt2):
    """A_ii = Σ_j W_j |m_ij c_ij|² + W_i |Σ_j m_ij c_ij − b_i|² + κ_i/Δt² (each neighbour listed once per row); with
    carriers, the sum of these over the row and its dummies' rows (the cross terms left out: a positive diagonal
    scaling, exact only without carriers)."""
    ox, oy = (op.sx, op.sy) if op.balance is None else (op.sx - op.balance[0], op.sy - op.balance[1])
    d = jnp.sum(op.w[op.j] * (op.cx**2 + op.cy**2), axis=1) + op.w * (ox**2 + oy**2)
    return gather_rows(op, d) + kappa_dt2


def wall_compressibility(pairs: ops.Pairs, re: float, n0: float, kappa0, fluid):
    """κ_w,i = (1/n0) Σ_{j fluid, r < re} w_ij κ0_j: the compressibility of the fluid in a row's kernel, weighted
    by its share of the lattice number density (half of κ_fluid at a flat wall, 0 at a dry wall)."""
    w = ops.pair_weights(pairs, re, fluid)
    return jnp.sum(w * kappa0[pairs.j], axis=1) / n0


class ExactSystem(NamedTuple):
    """The exact PPE, scaled by its diagonal: Â = D^{-1/2} A D^{-1/2} on the unknown rows, identity elsewhere.

    Same fields as ``jcmps.ppe.PPESystem`` where they mean the same (sqrt_diag, rhs, unknown, density_scale), so
    ``jcmps.ppe.tolerance`` serves both."""

    op: ExactOperator
    kappa_dt2: jax.Array
    sqrt_diag: jax.Array
    rhs: jax.Array
    unknown: jax.Array
    density_scale: jax.Array


def assemble(op: ExactOperator, member, dirichlet, kappa, source, p_old, dt) -> ExactSystem:
    """Rows: members (fluid, wall) off the free surface with a positive diagonal; b = E^T S/Δt + κ p^k/Δt² (with
    carriers a wall row's source collects its dummies' sources, ``source`` given at every particle)."""
    kdt = jnp.where(member, kappa, 0.0) / dt**2
    diag = diagonal(op, kdt)
    unknown = member & ~dirichlet & (diag > 0)
    sqrt_diag = jnp.sqrt(jnp.where(unknown, diag, 1.0))
    b = gather_rows(op, source / dt) + kappa * p_old / dt**2
    rhs = jnp.where(unknown, b / sqrt_diag, 0.0)
    density_scale = dt**2 * jnp.max(jnp.where(unknown, sqrt_diag, 0.0))
    return ExactSystem(op=op, kappa_dt2=kdt, sqrt_diag=sqrt_diag, rhs=rhs, unknown=unknown,
                       density_scale=density_scale)


def matvec(system: ExactSystem, y):
    """Â y = D^{-1/2} A D^{-1/2} y on unknown rows, y on the others."""
    p = jnp.where(system.unknown, y / system.sqrt_diag, 0.0)
    ap = apply(system.op, p, system.kappa_dt2)
    return jnp.where(system.unknown, ap / system.sqrt_diag, y)


def scaled(system: ExactSystem, apply_fn):
    """y ↦ D^{-1/2} (apply_fn(D^{-1/2} y)) on the unknown rows, y on the others, for an operator p ↦ A p."""

    def mv(y):
        ap = apply_fn(jnp.where(system.unknown, y / system.sqrt_diag, 0.0))
        return jnp.where(system.unknown, ap / system.sqrt_diag, y)

    return mv


def pressure(system: ExactSystem, y):
    """p = y / √D on the unknown rows, 0 elsewhere."""
    return jnp.where(system.unknown, y / system.sqrt_diag, 0.0)


def acceleration(op: ExactOperator, p, difference: bool = False):
    """W M G E p (or W M G_d E p) = the pressure acceleration of the projection, u^{k+1} = u* − Δt · this (0 where
    W = 0)."""
    return op.w * (gradient_difference if difference else gradient)(op, extend(op, p))


def preconditioner(system: ExactSystem, laplacian_system, j, opts, cell_xy=None, grid_shape=None):
    """r ↦ M r for CG on Â, or None: the MPS-Laplacian system's preconditioner (``jcmps.ppe.preconditioner`` on
    ``laplacian_system``, an approximate inverse of Â_L = D_L^{-1/2} A_L D_L^{-1/2}), rescaled to this system's
    diagonal, M = S M_L S with S = √(D/D_L) (A ≈ A_L spectrally gives Â^{-1} ≈ S Â_L^{-1} S). Symmetric positive
    definite whenever M_L is. None where that preconditioner is None (plain CG on the unit-diagonal Â), and for
    ``"chebyshev"`` (its Gershgorin bound needs the assembled rows)."""
    from . import ppe

    if laplacian_system is None or opts.preconditioner == "chebyshev":
        return None
    inner = ppe.preconditioner(laplacian_system, j, opts, cell_xy, grid_shape)
    if inner is None:
        return None
    both = system.unknown & laplacian_system.unknown
    s = jax.lax.stop_gradient(jnp.where(both, system.sqrt_diag / laplacian_system.sqrt_diag, 1.0))
    return lambda r: s * inner(s * r)


def solve(system: ExactSystem, p_guess, opts, precond=None, apply_fn=None):
    """Solve Â y = b̂ by CG (warm-started from ``p_guess``) inside ``lax.custom_linear_solve`` (Â is symmetric, so
    the adjoint solve reuses the forward matvec); with ``apply_fn`` (p ↦ A p, any operator: ``"exact_difference"``)
    by GMRES, with an adjoint GMRES solve on the transposed matvec. Returns a ``jcmps.ppe.PPESolution``."""
    import dataclasses

    from . import ppe

    if apply_fn is not None:
        opts = dataclasses.replace(opts, method="gmres")
        precond = None
        mv = scaled(system, apply_fn)
    else:
        mv = lambda y: matvec(system, y)  # noqa: E731
    y0 = jnp.where(system.unknown, system.sqrt_diag * p_guess, 0.0) if opts.warm_start else jnp.zeros_like(system.rhs)
    y0 = jax.lax.stop_gradient(y0)
    atol = ppe.tolerance(system, opts)

    def forward(mv_, b):
        return ppe._solve_with(opts, mv_, b, y0, precond, atol)

    def adjoint(mv_, b):
        return ppe._solve_with(opts, mv_, b, jnp.zeros_like(b), precond)

    if apply_fn is not None:
        y, iters = jax.lax.custom_linear_solve(mv, system.rhs, forward, adjoint, has_aux=True)
    else:
        y, iters = jax.lax.custom_linear_solve(mv, system.rhs, forward, adjoint, symmetric=opts.method == "cg",
                                               has_aux=True)
    y = ppe.checkpoint_name(y, ppe.SOLUTION_NAME)
    bmax = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs)))
    bmax = jnp.where(bmax > 0, bmax, 1.0)
    rel = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs - mv(y)))) / bmax
    rel0 = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs - mv(y0)))) / bmax
    converged = rel * bmax <= 2 * atol
    return ppe.PPESolution(p=pressure(system, y), iters=iters, residual=rel, initial_residual=rel0,
                           converged=converged)
