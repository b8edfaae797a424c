"""The projection: u^{k+1} = u* − Δt ⟨(1/ρ)∇p^{k+1}⟩ on fluid particles.

Dummy particles enter the gradient with the pressure of their wall particle extrapolated hydrostatically,
p_d = p_w + ρ g·(r_d − r_w), so a wall's stencil is as full as the interior's. The gradient's form is
``scheme.gradient`` (``jcmps.operators.gradient``), with the GC matrix C_i where ``scheme.gc``.
Multiphase: the pair density 2/(ρ̃_i + ρ̃_j) inside the sum, as in the PPE Laplacian; the standard form is split
into its difference part (with the pair density) and the repulsive offset (p_i − p̂_i)/ρ̃_i.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import operators as ops


def extended_pressure(p, rho, state, pos_star, gravity, dummy):
    """p at members, p_w + ρ_w g·(r_d − r_w) at each dummy d of wall particle w (its ``anchor``)."""
    anchor = state.anchor
    return jnp.where(dummy, p[anchor] + rho[anchor] * (gravity @ (pos_star - pos_star[:, anchor])), p)


class SinglePhaseGradient(eqx.Module):
    """⟨∇p⟩/ρ0 with the scheme's form, block by block over the list (the "cmps" form over the whole list)."""

    form: str = eqx.field(static=True)
    gc: bool = eqx.field(static=True)
    gc_det_min: float = eqx.field(static=True)  # GC falls back to the plain gradient below this det

    def pair_sums(self, pairs, model) -> dict:
        """The GC matrix C_i of one block of rows, where the scheme corrects the gradient."""
        return {"corr": ops.gc_matrix(pairs, model.re_n, model.n0_n, None, self.gc_det_min)[0]} if self.gc else {}

    def acceleration(self, p_ext, rho, ctx, state, model):
        corr = ctx.geo["corr"] if self.gc else None

        def grad_rows(pb):
            return ops.gradient(p_ext, pb, model.re_n, model.n0_n, self.form, None, corr).T

        # the "cmps" form reads φ̂ of the neighbours: the whole list
        grad = grad_rows(ctx.pairs) if self.form == "cmps" else ops.map_rows(grad_rows, ctx.pos_star, ctx.nl.idx,
                                                                                     rows=model.pair_rows)
        return grad.T / rho

    def __call__(self, p, rho, ctx, state, phys, model):
        m = ctx.masks
        p_ext = extended_pressure(p, rho, state, ctx.pos_star, phys.gravity, m.dummy)
        accel = self.acceleration(p_ext, rho, ctx, state, model)
        return jnp.where(m.fluid, ctx.vel_star - ctx.dt * accel, state.vel)


class MultiphaseGradient(SinglePhaseGradient):
    """⟨(1/ρ)∇p⟩ with the pair density 2/(ρ̃_i + ρ̃_j); the standard form split (see the module docstring)."""

    def acceleration(self, p_ext, rho, ctx, state, model):
        m, pairs = ctx.masks, ctx.pairs
        corr = ctx.geo["corr"] if self.gc else None
        rho_all = jnp.where(m.dummy, rho[state.anchor], rho)
        pair_inv_rho = 2.0 / (rho_all[:, None] + rho_all[pairs.j])
        if self.form != "standard":
            return ops.gradient(p_ext, pairs, model.re_n, model.n0_n, self.form, m.active, corr, pair_inv_rho)
        accel = ops.gradient(p_ext, pairs, model.re_n, model.n0_n, "difference", m.active, corr, pair_inv_rho)
        offset = ops.gradient(p_ext, pairs, model.re_n, model.n0_n, "offset", m.active, corr)
        return accel + jnp.where(m.fluid, offset / rho, 0.0)
