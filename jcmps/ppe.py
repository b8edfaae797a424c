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

which is dimensionless and O(1) whatever the units (what float CG and lineax's breakdown checks need). Rows that
are not unknown are identity rows with zero right-hand side.

The solve runs through lineax (CG or GMRES) inside ``lax.custom_linear_solve``, so gradients are implicit
(an adjoint solve with Âᵀ) and every solve's tolerance is relative to its own right-hand side.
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
    """

    coef: jax.Array
    sqrt_diag: jax.Array
    rhs: jax.Array
    unknown: jax.Array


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


def source_hs(dndt_star, n, dndt_now, n0, dt, with_ecs: bool, n_ref=None, scale=1.0, relaxation=0.0):
    """S_i = (s/n0)(Dn/Dt)*_i [+ ECS_i] [+ γ_d s (n_i − n_ref,i)/(n0 Δt)], in 1/s.

    ECS and the relaxation term pull n towards ``n_ref`` (n0 unless given: the gas band edge).
    """
    ref = n0 if n_ref is None else n_ref
    s = scale * dndt_star / n0
    if with_ecs:
        s = s + ecs(n, dndt_now, ref, n0, dt, scale)
    if relaxation:
        s = s + relaxation * scale * (n - ref) / (n0 * dt)
    return s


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
             closed_compatibility: bool = False) -> PPESystem:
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
    """
    a = lap_w * (2.0 / (rho[:, None] + rho[j]))
    a = jnp.where(member[j], a, 0.0)
    diag = jnp.sum(a, axis=1) + kappa / dt**2
    unknown = member & ~dirichlet & (diag > 0)
    safe_diag = jnp.where(unknown, diag, 1.0)
    sqrt_diag = jnp.sqrt(safe_diag)
    both = unknown[:, None] & unknown[j]
    coef = jnp.where(both, a / (sqrt_diag[:, None] * sqrt_diag[j]), 0.0)
    if closed_compatibility:
        source = closed_domain_compatibility(source, kappa, unknown, member & dirichlet)
    b = source / dt + kappa * p_old / dt**2
    rhs = jnp.where(unknown, b / sqrt_diag, 0.0)
    return PPESystem(coef=coef, sqrt_diag=sqrt_diag, rhs=rhs, unknown=unknown)


def matvec(system: PPESystem, j, y):
    """Â y = y − Σ_j â_ij y_j."""
    return y - jnp.sum(system.coef * y[j], axis=1)


def _lineax_solver(opts: SolverOptions, atol):
    if opts.method == "cg":
        return lx.CG(rtol=0.0, atol=atol, max_steps=opts.max_iters)
    return lx.GMRES(rtol=0.0, atol=atol, max_steps=opts.max_iters, restart=50)


def _solve_with(opts: SolverOptions, mv, b, y0):
    """Solve mv(y) = b with lineax to ‖b − Â y‖_∞ ≤ tol ‖b‖_∞ (a tolerance relative to this right-hand side).

    lineax stops only when both the residual and the last update of the unknown are below its tolerance; the
    update test would force convergence far past ``tol`` and defeat warm starts. Solving for z = y / c with the
    operator c Â (c = UPDATE_SCALE / tol) leaves the residual test unchanged and makes the update test inactive.
    """
    bmax = jax.lax.stop_gradient(jnp.max(jnp.abs(b)))
    atol = opts.tol * jnp.where(bmax > 0, bmax, 1.0)
    c = UPDATE_SCALE / opts.tol
    tags = (lx.symmetric_tag, lx.positive_semidefinite_tag) if opts.method == "cg" else ()
    op = lx.FunctionLinearOperator(lambda z: c * mv(z), jax.ShapeDtypeStruct(b.shape, b.dtype), tags=tags)
    sol = lx.linear_solve(op, b, _lineax_solver(opts, atol), options={"y0": y0 / c}, throw=False)
    return c * sol.value, sol.stats["num_steps"]


UPDATE_SCALE = 1e6
SOLUTION_NAME = "ppe_solution"


def solve(system: PPESystem, j, p_guess, opts: SolverOptions) -> PPESolution:
    """Solve the scaled PPE, warm-started from ``p_guess``; returns p = y / √D with iteration count and residual."""
    mv = lambda y: matvec(system, j, y)  # noqa: E731
    y0 = jnp.where(system.unknown, system.sqrt_diag * p_guess, 0.0) if opts.warm_start else jnp.zeros_like(system.rhs)
    y0 = jax.lax.stop_gradient(y0)

    def forward(mv_, b):
        return _solve_with(opts, mv_, b, y0)

    def adjoint(mv_, b):
        return _solve_with(opts, mv_, b, jnp.zeros_like(b))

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
    converged = rel <= 2 * opts.tol
    p = jnp.where(system.unknown, y / system.sqrt_diag, 0.0)
    return PPESolution(p=p, iters=iters, residual=rel, initial_residual=rel0, converged=converged)
