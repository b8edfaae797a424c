"""The pressure Poisson equation: sources, the matrix-free operator and its solve.

With κ_i = 1/(ρ_i Cs_i²) (0 for an incompressible phase) the integrated PPE of Khayyer & Gotoh (2016) reads

    −⟨∇·((1/ρ)∇p^{k+1})⟩_i + κ_i p_i^{k+1}/Δt² = S_i/Δt + κ_i p_i^k/Δt²,

    ⟨∇·((1/ρ)∇p)⟩_i = Σ_j a_ij (p_j − p_i),   a_ij = L_ij · 2/(ρ_i + ρ_j),

with L_ij the Laplacian weight (HL: (s/n0)(5 − d) re/r³; standard: 2d/(λ n0) w) and the source S_i either
HS + ECS, S_i = (s/n0)(Dn/Dt)*_i + ECS_i (s the lattice normalisation of the HS divergence, see
``jcmps.kernels.hs_lattice_scale``), or the standard S_i = γ (n*_i − n0)/(n0 Δt).

Rows: *unknown* (fluid or wall particles not on the free surface), *Dirichlet* (free surface, p = 0) and
*excluded* (dummy and inactive particles). Dirichlet values are eliminated symmetrically, so the operator on the
unknowns is symmetric positive definite (a Dirichlet row or κ > 0 in every connected component). It is scaled
symmetrically by its diagonal D: Â = D^{-1/2} A D^{-1/2} has unit diagonal, so

    Â y = y − Σ_j â_ij y_j,   â_ij = a_ij / √(D_i D_j),   y = √D p,   b̂ = b / √D,

which is dimensionless and O(1) whatever the units (what float CG and its breakdown check need). Rows that
are not unknown are identity rows with zero right-hand side.

The solve (CG, ``conjugate_gradient``, or lineax's GMRES) runs inside ``lax.custom_linear_solve``, so gradients
are implicit (an adjoint solve with Âᵀ) and every solve's tolerance is relative to its own right-hand side.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import lineax as lx
from jax.ad_checkpoint import checkpoint_name

from .config import SolverOptions


class PPESystem(NamedTuple):
    """A scaled PPE system.

    Attributes:
        coef: (N, K) â_ij, zero unless both i and j are unknown rows.
        sqrt_diag: (N,) √D_i (1 on non-unknown rows).
        rhs: (N,) b̂.
        unknown: (N,) bool, rows solved for.
        density_scale: () max over unknown rows of Δt² √D_i/(1 + f_i): a scaled residual r̂ bounds the one-step
            number-density error it leaves by |δn_i/n0| ≲ Δt² |r_i|/(1 + f_i) = Δt² √D_i |r̂_i|/(1 + f_i) ≤
            density_scale ‖r̂‖_∞ (see ``tolerance``). f_i is a blended row's penalty (0 elsewhere): that row is
            (1 + f_i) = 1/(1 − φ_i) times the blend (1 − φ_i)(interior row) + φ_i (p_i − p_D,i), so its residual
            weighs on the density through its interior part only.
    """

    coef: jax.Array
    sqrt_diag: jax.Array
    rhs: jax.Array
    unknown: jax.Array
    density_scale: jax.Array | float = 0.0


class PPESolution(NamedTuple):
    """p, iteration count, final and initial relative residuals ‖b̂ − Â y‖_∞/‖b̂‖_∞, convergence flag."""

    p: jax.Array
    iters: jax.Array
    residual: jax.Array
    initial_residual: jax.Array
    converged: jax.Array


def ecs(n, dndt, n_ref, n0, dt, scale=1.0):
    """Error-compensating source (Khayyer & Gotoh 2011), in 1/s.

    α_i = s (n_i − n_ref,i)/n0, β_i = s (Δt/n0)(Dn/Dt)_i, ECS_i = |α_i| (s/n0)(Dn/Dt)_i + |β_i| α_i/Δt, with s the
    HS normalisation (1 as published). ``n_ref`` is n0 for the liquid; the gas ECS passes the violated band edge.
    """
    alpha = scale * (n - n_ref) / n0
    beta = scale * dt * dndt / n0
    return jnp.abs(alpha) * scale * dndt / n0 + jnp.abs(beta) * alpha / dt


def source_hs(dndt_star, n, dndt_now, n0, dt, with_ecs: bool, n_ref=None, scale=1.0):
    """S_i = (s/n0)(Dn/Dt)*_i [+ ECS_i], in 1/s; ECS pulls n towards ``n_ref`` (n0 unless given: the gas band
    edge)."""
    ref = n0 if n_ref is None else n_ref
    s = scale * dndt_star / n0
    if with_ecs:
        s = s + ecs(n, dndt_now, ref, n0, dt, scale)
    return s


def relaxation_term(n, n_ref, n0, dt, gamma, scale=1.0):
    """γ s (n_i − n_ref,i)/(n0 Δt), in 1/s: the source term that pulls n towards n_ref whatever its (Dn/Dt)^k."""
    return gamma * scale * (n - n_ref) / (n0 * dt)


def source_standard(n, n0, dt, relaxation):
    """S_i = γ (n*_i − n0)/(n0 Δt), in 1/s (so that S/Δt is the classic γ(n* − n0)/(n0 Δt²))."""
    return relaxation * (n - n0) / (n0 * dt)


def closed_domain_compatibility(source, kappa, unknown, dirichlet):
    """Source of a domain without any Dirichlet row, made compatible: S_i − κ_i Σ_k S_k / Σ_k κ_k (sums over
    the unknown rows); the source unchanged where a Dirichlet row exists (or where Σ κ = 0).

    The Laplacian rows sum to zero (a_ij = a_ji), so summing the PPE over a closed domain gives
    Σ κ_i (p_i^{k+1} − p_i^k)/Δt = Σ S_i: the net discrete divergence goes into the compressible rows alone. In a
    rigid closed box the true net divergence is zero (∮ u·n = 0), so a non-zero Σ S is an error of the discrete
    divergence; this correction removes it so that Σ κ_i p_i stays constant (the gas volume of a rigid box with an
    incompressible liquid is constant). Since A·1 = κ/Δt², subtracting κ_i c from the source shifts the solution
    by the uniform −Δt c: the correction changes the pressure level only, never a pressure difference.
    """
    closed = ~jnp.any(dirichlet)
    total_s = jnp.sum(jnp.where(unknown, source, 0.0))
    total_k = jnp.sum(jnp.where(unknown, kappa, 0.0))
    c = jnp.where(closed & (total_k > 0), total_s / jnp.where(total_k > 0, total_k, 1.0), 0.0)
    return source - kappa * c


def assemble(lap_w, j, member, dirichlet, rho, kappa, source, p_old, dt,
             closed_compatibility: bool = False, dirichlet_value=None, penalty=None) -> PPESystem:
    """Build the scaled system from the Laplacian weights.

    Args:
        lap_w: (N, K) L_ij on pairs of PPE members within the PPE radius (0 elsewhere).
        j: (N, K) neighbour indices.
        member: (N,) bool, fluid or wall particle (has a pressure).
        dirichlet: (N,) bool, free-surface rows (p = 0).
        rho: (N,) density used in the variable-density weight.
        kappa: (N,) compressibility 1/(ρ Cs²).
        source: (N,) S_i [1/s].
        p_old: (N,) pressure of the previous step.
        dt: time step.
        closed_compatibility: apply ``closed_domain_compatibility`` to the source (static).
        dirichlet_value: (N,) p_D of the free-surface rows, or None for p_D = 0; an unknown row i takes
            Σ_{j Dirichlet} a_ij p_D,j on its right-hand side.
        penalty: (N,) f_i ≥ 0 of the blended surface rows, or None: f_i Σ_j a_ij on the diagonal and
            f_i Σ_j a_ij p_D,i on the right-hand side (``jcmps.scheme.surface``, ``scheme.surface_blend``).
    """
    a = lap_w * (2.0 / (rho[:, None] + rho[j]))
    a = jnp.where(member[j], a, 0.0)
    lap_diag = jnp.sum(a, axis=1)
    diag = lap_diag + kappa / dt**2
    if penalty is not None:
        sigma = penalty * lap_diag
        diag = diag + sigma
    unknown = member & ~dirichlet & (diag > 0)
    safe_diag = jnp.where(unknown, diag, 1.0)
    sqrt_diag = jnp.sqrt(safe_diag)
    both = unknown[:, None] & unknown[j]
    coef = jnp.where(both, a / (sqrt_diag[:, None] * sqrt_diag[j]), 0.0)
    if closed_compatibility:
        source = closed_domain_compatibility(source, kappa, unknown, member & dirichlet)
    b = source / dt + kappa * p_old / dt**2
    if dirichlet_value is not None:
        known = member & dirichlet
        b = b + jnp.sum(jnp.where(known[j], a * dirichlet_value[j], 0.0), axis=1)
        if penalty is not None:
            b = b + sigma * dirichlet_value
    rhs = jnp.where(unknown, b / sqrt_diag, 0.0)
    # a blended row is (1 + f_i) times the blend of its interior row: its residual in density terms is r_i/(1 + f_i)
    density_weight = sqrt_diag if penalty is None else sqrt_diag / (1.0 + penalty)
    density_scale = dt**2 * jnp.max(jnp.where(unknown, density_weight, 0.0))
    return PPESystem(coef=coef, sqrt_diag=sqrt_diag, rhs=rhs, unknown=unknown, density_scale=density_scale)


def tolerance(system: PPESystem, opts: SolverOptions, b=None):
    """Absolute stopping threshold on ‖b̂ − Â y‖_∞: tol ‖b̂‖_∞, or, with ``density_tol`` ε > 0, the larger of that and
    ε / max_i(Δt² √D_i).

    The unscaled residual r_i = √D_i r̂_i [1/s²] is an error Δt r_i in the velocity divergence that the projection
    leaves (the PPE is Δt ∇·u^{k+1} = Δt(∇·u* − Δt ∇·(∇p/ρ)), so that a residual r_i leaves Δt r_i), hence a
    one-step number-density error |δn_i/n0| ≈ Δt² |r_i|. Stopping at ‖r̂‖_∞ ≤ ε / max_i(Δt² √D_i) bounds that error
    by ε at every particle: a relative density error per step ε, far below the percent-level density deviations
    that the scheme tolerates (free surface at n < 0.97 n0) and that ECS corrects.
    """
    b = system.rhs if b is None else b
    bmax = jax.lax.stop_gradient(jnp.max(jnp.abs(b)))
    atol = opts.tol * jnp.where(bmax > 0, bmax, 1.0)
    if opts.density_tol > 0:
        scale = jax.lax.stop_gradient(jnp.asarray(system.density_scale))
        atol = jnp.maximum(atol, jnp.where(scale > 0, opts.density_tol / scale, 0.0))
    return atol


def matvec(system: PPESystem, j, y):
    """Â y = y − Σ_j â_ij y_j."""
    return y - jnp.sum(system.coef * y[j], axis=1)


def slot_major(system: PPESystem, j):
    """(â, j) transposed to neighbour-slot-major layout (K, N), the layout ``slot_matvec`` reads."""
    return system.coef.T, j.T


def slot_matvec(coef_t, j_t, y):
    """Â y = y − Σ_k â_{i,k} y_{j(i,k)}, accumulated one neighbour slot k at a time from slot-major (K, N) arrays.

    The same product as ``matvec`` up to summation order, without the N × K temporary of gathered y that
    ``matvec``'s row reduction writes and reads back (single-threaded on the spun-up dam break, 2-core CPU, 32 MiB
    L3: 0.29 against 0.36 ms at 19 604 rows, 8.0 against 23.6 ms at 272 720, where the temporary no longer fits in
    the cache). The slots are a ``fori_loop``, not K unrolled terms: the same sums in the same order, a twelfth of
    the program (every step program holds several products), 5–6 s less compile time per step program, and the
    same time per step (docs/benchmarks.md)."""
    return jax.lax.fori_loop(0, j_t.shape[0], lambda k, acc: acc - coef_t[k] * y[j_t[k]], y)


RESIDUAL_EVERY = 10  # CG recomputes its residual as b − Â y every this many iterations (rounding drift)


def conjugate_gradient(mv, b, y0, precond, atol, max_iters: int):
    """Preconditioned CG for Â y = b from y0, stopped once ‖r‖_∞ ≤ atol (or after ``max_iters`` iterations).

    r_0 = b − Â y_0, d_{−1} = 0; each iteration k: z = M r_k, γ_k = z·r_k, d_k = z + (γ_k/γ_{k−1}) d_{k−1}
    (d_0 = z), α = γ_k/(d_k·Â d_k), y += α d_k, r_{k+1} = r_k − α Â d_k (every ``RESIDUAL_EVERY``-th iteration
    b − Â y instead, against rounding drift). ``precond`` is M (symmetric positive definite) or None (M = I). A
    step whose d·Â d is not positive (the operator is not positive definite there) gives NaN, which the step's
    blow-up check reports. Returns (y, iterations).

    Written out rather than taken from lineax (whose CG is the same iteration): M appears once in the loop, so
    the preconditioner (a whole multigrid V-cycle) is traced and compiled once per solve rather than twice, and
    the loop carries no update-size test (docs/benchmarks.md, "Compile time across runs").
    """
    m = (lambda r: r) if precond is None else precond
    tiny = 100 * jnp.finfo(b.dtype).eps * b.size

    def going(c):
        _, r, _, _, k = c
        return (k < max_iters) & (jnp.max(jnp.abs(r)) > atol)

    def iterate(c):
        y, r, d, gamma_old, k = c
        z = m(r)
        gamma = jnp.vdot(z, r)
        d = z + jnp.where(k > 0, gamma / gamma_old, 0.0) * d
        q = mv(d)
        dq = jnp.vdot(d, q)
        alpha = jnp.where(dq > tiny * jnp.abs(gamma), gamma / dq, jnp.nan)
        y = y + alpha * d
        k = k + 1
        r = jax.lax.cond(k % RESIDUAL_EVERY == 0, lambda: b - mv(y), lambda: r - alpha * q)
        return y, r, d, gamma, k

    start = (y0, b - mv(y0), jnp.zeros_like(b), jnp.ones((), b.dtype), jnp.int32(0))
    y, _, _, _, k = jax.lax.while_loop(going, iterate, start)
    return y, k


def _gmres(opts: SolverOptions, mv, b, y0, atol):
    """GMRES (restart 50) through lineax for ``solver.method = "gmres"``; lineax also stops on the size of its
    last update, which solving for z = y / c with c Â (c = UPDATE_SCALE / tol) makes inactive."""
    c = UPDATE_SCALE / opts.tol
    struct = jax.ShapeDtypeStruct(b.shape, b.dtype)
    op = lx.FunctionLinearOperator(lambda z: c * mv(z), struct)
    sol = lx.linear_solve(op, b, lx.GMRES(rtol=0.0, atol=atol, max_steps=opts.max_iters, restart=50),
                          options={"y0": y0 / c}, throw=False)
    return c * sol.value, sol.stats["num_steps"]


def _solve_with(opts: SolverOptions, mv, b, y0, precond=None, atol=None):
    """Solve mv(y) = b to ‖b − Â y‖_∞ ≤ atol, by default tol ‖b‖_∞ (a tolerance relative to this right-hand
    side): preconditioned CG (``conjugate_gradient``), or unpreconditioned GMRES."""
    if atol is None:
        bmax = jax.lax.stop_gradient(jnp.max(jnp.abs(b)))
        atol = opts.tol * jnp.where(bmax > 0, bmax, 1.0)
    if opts.method == "cg":
        return conjugate_gradient(mv, b, y0, precond, atol, opts.max_iters)
    return _gmres(opts, mv, b, y0, atol)


def preconditioner(system: PPESystem, j, opts: SolverOptions, cell_xy=None, grid_shape=None, slots=None):
    """The map r ↦ M r of ``opts.preconditioner`` for this system, or None (plain CG).

    * ``"none"``, ``"jacobi"``: None. Â has a unit diagonal, so Jacobi is the identity.
    * ``"auto"``: ``"multigrid"`` for at least ``multigrid_min_particles`` rows (the state's capacity, a static
      shape), else ``"none"``.
    * ``"chebyshev"``: the degree-``chebyshev_degree`` Chebyshev polynomial on [λ_max/``chebyshev_ratio``, λ_max],
      λ_max the Gershgorin bound 1 + max_i Σ_j â_ij (``chebyshev``).
    * ``"multigrid"``: one V-cycle of the cell-grid aggregation multigrid (``multigrid``, ``vcycle``); needs the
      cell coordinates of every particle on the neighbour grid and the grid shape (without them: plain CG).

    Every M is symmetric positive definite and built from stop-gradient values (it sets the convergence rate,
    not the solution). GMRES runs unpreconditioned. ``slots``: the system's ``slot_major`` arrays, when the caller
    has them already (``solve``), so that â is transposed once per solve.
    """
    kind = opts.preconditioner
    if kind == "auto":
        kind = "multigrid" if system.rhs.shape[0] >= opts.multigrid_min_particles else "none"
    if kind in ("none", "jacobi") or opts.method != "cg":
        return None
    coef = jax.lax.stop_gradient(system.coef)
    sys_ng = system._replace(coef=coef)
    coef_t, j_t = slot_major(sys_ng, j) if slots is None else (jax.lax.stop_gradient(slots[0]), slots[1])
    mv = lambda y: slot_matvec(coef_t, j_t, y)  # noqa: E731
    if kind == "chebyshev":
        lam = gershgorin(jnp.ones_like(system.rhs), jnp.sum(jnp.abs(coef), axis=1))
        one = jnp.ones_like(system.rhs)
        return lambda r: chebyshev(mv, one, r, lam, opts.chebyshev_ratio, opts.chebyshev_degree)
    if cell_xy is None or grid_shape is None:  # a system without a cell grid (e.g. assembled by hand)
        return None
    dtype = jnp.float32 if opts.multigrid_float32 else coef.dtype
    sys_p = sys_ng._replace(coef=coef.astype(dtype), rhs=system.rhs.astype(dtype))
    coef_pt = coef_t.astype(dtype)
    mv_p = lambda y: slot_matvec(coef_pt, j_t, y)  # noqa: E731
    mg = multigrid(sys_p, j, cell_xy, grid_shape, opts.multigrid_coarsest)
    # built once per solve: keep XLA from fusing (recomputing) parts of the setup inside the CG loop
    mg = jax.lax.optimization_barrier(mg)
    return lambda r: vcycle(mg, mv_p, r.astype(dtype), grid_shape, opts).astype(r.dtype)


UPDATE_SCALE = 1e6
SOLUTION_NAME = "ppe_solution"


def solve(system: PPESystem, j, p_guess, opts: SolverOptions, cell_xy=None, grid_shape=None) -> PPESolution:
    """Solve the scaled PPE, warm-started from ``p_guess``; returns p = y / √D with iteration count and residual.

    ``cell_xy`` ((ix, iy) of every particle on the neighbour grid) and ``grid_shape`` are needed by the multigrid
    preconditioner only (see ``preconditioner``)."""
    coef_t, j_t = slot_major(system, j)  # transposed once per solve, read by every product of the solve
    precond = preconditioner(system, j, opts, cell_xy, grid_shape, (coef_t, j_t))
    mv = lambda y: slot_matvec(coef_t, j_t, y)  # noqa: E731
    y0 = jnp.where(system.unknown, system.sqrt_diag * p_guess, 0.0) if opts.warm_start else jnp.zeros_like(system.rhs)
    y0 = jax.lax.stop_gradient(y0)

    atol = tolerance(system, opts)

    def forward(mv_, b):
        return _solve_with(opts, mv_, b, y0, precond, atol)

    def adjoint(mv_, b):
        return _solve_with(opts, mv_, b, jnp.zeros_like(b), precond)

    # Â is symmetric by construction (a_ij = a_ji, symmetric diagonal scaling): with CG the adjoint solve reuses
    # the forward matvec (gathers) instead of its autodiff transpose (scatter-adds, several times slower on CPU)
    y, iters = jax.lax.custom_linear_solve(mv, system.rhs, forward, adjoint, symmetric=opts.method == "cg",
                                           has_aux=True)
    # named so that a checkpointed rollout can keep the solution instead of re-solving when it recomputes a step
    y = checkpoint_name(y, SOLUTION_NAME)
    bmax = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs)))
    bmax = jnp.where(bmax > 0, bmax, 1.0)
    rel = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs - mv(y)))) / bmax
    rel0 = jax.lax.stop_gradient(jnp.max(jnp.abs(system.rhs - mv(y0)))) / bmax
    converged = rel * bmax <= 2 * atol
    p = jnp.where(system.unknown, y / system.sqrt_diag, 0.0)
    return PPESolution(p=p, iters=iters, residual=rel, initial_residual=rel0, converged=converged)


# ----------------------------------------------------------------------------------------------------------------
# Preconditioners (all symmetric positive definite linear maps, fixed for one solve, so CG stays valid)
# ----------------------------------------------------------------------------------------------------------------


def chebyshev(mv, inv_diag, r, lam_max, ratio: float, degree: int):
    """x = q(D⁻¹A) D⁻¹ r: ``degree`` steps of the Chebyshev iteration for A x = r from x = 0 on [λ_max/ratio, λ_max].

    With θ = (b + a)/2, δ = (b − a)/2, σ = θ/δ, ρ_0 = 1/σ: d_0 = D⁻¹r/θ, x_1 = d_0, and for k ≥ 1
    ρ_k = 1/(2σ − ρ_{k−1}), d_k = ρ_k ρ_{k−1} d_{k−1} + (2ρ_k/δ) D⁻¹(r − A x_k), x_{k+1} = x_k + d_k.
    The error polynomial is 1 − λ q(λ) = T_m((b + a − 2λ)/(b − a)) / T_m(σ), below 1 in modulus on (0, b], so
    q(λ) > 0 there: with b ≥ λ_max(D⁻¹A) (a Gershgorin bound) the map r ↦ x is symmetric positive definite
    for any a in (0, b), which is what a CG preconditioner needs. Used as the polynomial preconditioner (a
    small a: an approximate inverse) and as the multigrid smoother (a = b/ratio with ratio ~ 4-8: it damps the
    upper part of the spectrum).
    """
    b = lam_max
    a = lam_max / ratio
    theta, delta = 0.5 * (b + a), 0.5 * (b - a)
    sigma = theta / delta
    rho = 1.0 / sigma
    d = inv_diag * r / theta
    x = d
    for _ in range(degree - 1):
        rho_new = 1.0 / (2.0 * sigma - rho)
        d = rho_new * rho * d + (2.0 * rho_new / delta) * inv_diag * (r - mv(x))
        x = x + d
        rho = rho_new
    return x


def gershgorin(diag, offdiag_abs_rowsum):
    """Upper bound max_i (1 + Σ_j |A_ij|/A_ii) on the spectrum of D⁻¹A (D = diag A)."""
    return jnp.max(1.0 + offdiag_abs_rowsum / diag)


_OFFSETS = tuple((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1))


class StencilLevel(NamedTuple):
    """A coarse operator on a (nx, ny) grid of aggregates: ``stencil[x, y, a + 1, b + 1]`` couples aggregate
    (x, y) to (x + a, y + b). Empty aggregates carry an identity row."""

    stencil: jax.Array  # (nx, ny, 3, 3)
    inv_diag: jax.Array  # (nx, ny)
    lam_max: jax.Array  # () Gershgorin bound of D⁻¹A


def stencil_matvec(stencil, u):
    """(A u)[x, y] = Σ_{a,b ∈ {−1,0,1}} A[x, y, a, b] u[x + a, y + b] (zero outside the grid)."""
    nx, ny = u.shape
    up = jnp.pad(u, 1)
    out = jnp.zeros_like(u)
    for a in range(3):
        for b in range(3):
            out = out + stencil[:, :, a, b] * up[a:a + nx, b:b + ny]
    return out


def _stencil_level(stencil) -> StencilLevel:
    """Identity rows on empty aggregates, the inverse diagonal and the Gershgorin bound."""
    diag = stencil[:, :, 1, 1]
    empty = diag <= 0
    stencil = jnp.where(empty[:, :, None, None], 0.0, stencil)
    stencil = stencil.at[:, :, 1, 1].set(jnp.where(empty, 1.0, diag))
    diag = stencil[:, :, 1, 1]
    offsum = jnp.sum(jnp.abs(stencil), axis=(2, 3)) - jnp.abs(diag)
    return StencilLevel(stencil, 1.0 / diag, gershgorin(diag, offsum))


def coarsen_stencil(stencil):
    """Galerkin Pᵀ A P for aggregates of 2 × 2 cells (P piecewise constant): a 9-point stencil stays 9-point.

    A_c[X, Y; A, B] = Σ over fine (x, y) in (X, Y) and offsets (a, b) with ((x + a) // 2 − X, (y + b) // 2 − Y) =
    (A, B) of A[x, y; a, b]."""
    nx, ny = stencil.shape[:2]
    cx, cy = (nx + 1) // 2, (ny + 1) // 2
    x = jnp.arange(nx)[:, None, None, None]
    y = jnp.arange(ny)[None, :, None, None]
    a = jnp.arange(-1, 2)[None, None, :, None]
    b = jnp.arange(-1, 2)[None, None, None, :]
    ox = (x + a) // 2 - x // 2 + 1
    oy = (y + b) // 2 - y // 2 + 1
    shape = (nx, ny, 3, 3)
    target = ((jnp.broadcast_to(x // 2, shape) * cy + jnp.broadcast_to(y // 2, shape)) * 3
              + jnp.broadcast_to(ox, shape)) * 3 + jnp.broadcast_to(oy, shape)
    out = jax.ops.segment_sum(stencil.reshape(-1), target.reshape(-1), num_segments=cx * cy * 9)
    return out.reshape(cx, cy, 3, 3)


def restrict2(u):
    """Pᵀ u for 2 × 2 aggregates: sums of the four fine values (grid padded to even sizes)."""
    nx, ny = u.shape
    u = jnp.pad(u, ((0, nx % 2), (0, ny % 2)))
    return u.reshape(u.shape[0] // 2, 2, u.shape[1] // 2, 2).sum(axis=(1, 3))


def prolong2(u, shape):
    """P u for 2 × 2 aggregates: each fine cell takes its aggregate's value."""
    return jnp.repeat(jnp.repeat(u, 2, axis=0), 2, axis=1)[: shape[0], : shape[1]]


class Multigrid(NamedTuple):
    """Aggregation multigrid hierarchy of one scaled PPE system (see ``multigrid``)."""

    cell: jax.Array  # (N,) aggregate (cell) of each unknown row; n_cells for other rows
    lam_max: jax.Array  # Gershgorin bound of the fine operator
    levels: tuple  # StencilLevel per coarse level, finest first
    coarse_factor: jax.Array  # Cholesky factor of the coarsest operator (dense)


def multigrid(system: PPESystem, j, cell_xy, shape: tuple[int, int], coarsest: int) -> Multigrid:
    """Build the hierarchy: level 1 aggregates the unknown particles by cell of the neighbour grid (P_1 is 1 on
    (i, cell(i))), A_1 = P_1ᵀ Â P_1 is a 9-point stencil on the cell grid because every neighbour lies in one of the
    3 × 3 cells around its particle; further levels aggregate 2 × 2 cells (``coarsen_stencil``) until at most
    ``coarsest`` aggregates remain, where the operator is factorised densely.

    The hierarchy depends on the matrix only through stop-gradient values: it changes how fast CG converges,
    not what it converges to, so it carries no derivative.
    """
    coef = jax.lax.stop_gradient(system.coef)
    unknown = system.unknown
    nx, ny = shape
    ix, iy = cell_xy
    n_cells = nx * ny
    cell = jnp.where(unknown, ix * ny + iy, n_cells)
    # A_1[I, I + o] = (# unknowns in I) δ_o0 − Σ_{i ∈ I, j ∈ I + o} â_ij
    ox = ix[j] - ix[:, None] + 1
    oy = iy[j] - iy[:, None] + 1
    # one scatter-add of the pair coefficients into (cell, offset) slots
    seg = jnp.where(unknown[:, None] & (coef != 0), cell[:, None] * 9 + ox * 3 + oy, n_cells * 9)
    a1 = -jax.ops.segment_sum(coef.reshape(-1), seg.reshape(-1), num_segments=n_cells * 9 + 1)[:-1]
    count = jax.ops.segment_sum(unknown.astype(coef.dtype), cell, num_segments=n_cells + 1)[:-1]
    a1 = a1.reshape(nx, ny, 3, 3).at[:, :, 1, 1].add(count.reshape(nx, ny))
    levels = [_stencil_level(a1)]
    while levels[-1].stencil.shape[0] * levels[-1].stencil.shape[1] > coarsest:
        levels.append(_stencil_level(coarsen_stencil(levels[-1].stencil)))
    last = levels[-1].stencil
    cx, cy = last.shape[:2]
    # dense coarsest operator: row (x, y), column (x + a, y + b)
    xs = jnp.arange(cx)[:, None, None, None]
    ys = jnp.arange(cy)[None, :, None, None]
    a = jnp.arange(-1, 2)[None, None, :, None]
    b = jnp.arange(-1, 2)[None, None, None, :]
    tx, ty = xs + a, ys + b
    ok = (tx >= 0) & (tx < cx) & (ty >= 0) & (ty < cy)
    shape4 = (cx, cy, 3, 3)
    row = jnp.broadcast_to(xs * cy + ys, shape4)
    col = jnp.where(ok, tx * cy + ty, 0)
    dense = jnp.zeros((cx * cy, cx * cy), coef.dtype).at[row.reshape(-1), col.reshape(-1)].add(
        jnp.where(ok, last, 0.0).reshape(-1))
    factor = jnp.linalg.cholesky(dense)
    lam = gershgorin(jnp.ones_like(system.rhs), jnp.sum(jnp.abs(coef), axis=1))
    return Multigrid(cell=cell, lam_max=lam, levels=tuple(levels), coarse_factor=factor)


def vcycle(mg: Multigrid, mv, r, shape: tuple[int, int], opts: SolverOptions):
    """One symmetric V-cycle x = B r: Chebyshev pre-smoothing, coarse correction, the same post-smoothing.

    Pre- and post-smoother are the same polynomial in A and the coarsest solve is exact, so B is symmetric; it
    is positive definite because the smoother's error polynomial stays below 1 in modulus (see ``chebyshev``)."""
    nx, ny = shape
    deg, ratio = opts.smoother_degree, opts.smoother_ratio

    def smooth(mv_, inv_diag, lam, rhs, x=None):
        if x is None:  # from x = 0: no residual to form
            return chebyshev(mv_, inv_diag, rhs, lam, ratio, deg)
        return x + chebyshev(mv_, inv_diag, rhs - mv_(x), lam, ratio, deg)

    def level(k, rc):
        if k == len(mg.levels) - 1:
            flat = jax.scipy.linalg.cho_solve((mg.coarse_factor, True), rc.reshape(-1))
            return flat.reshape(rc.shape)
        lv = mg.levels[k]
        amv = lambda u: stencil_matvec(lv.stencil, u)  # noqa: E731
        x = smooth(amv, lv.inv_diag, lv.lam_max, rc)
        xc = level(k + 1, restrict2(rc - amv(x)))
        x = x + prolong2(xc, rc.shape)
        return smooth(amv, lv.inv_diag, lv.lam_max, rc, x)

    one = jnp.ones_like(r)
    x = smooth(mv, one, mg.lam_max, r)
    res = r - mv(x)
    rc = jax.ops.segment_sum(res, mg.cell, num_segments=nx * ny + 1)[:-1].reshape(nx, ny)
    xc = level(0, rc)
    x = x + jnp.where(mg.cell < nx * ny, xc.reshape(-1)[jnp.minimum(mg.cell, nx * ny - 1)], 0.0)
    return smooth(mv, one, mg.lam_max, r, x)
