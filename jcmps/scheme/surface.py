"""The free-surface test: which fluid and wall rows take the Dirichlet condition p = 0.

surface_i = member_i & (ñ_i < β n0) & (a_i > a_max or n_i < β_low n0), with a_i the asymmetry
|(1/n0) Σ_j w_ij r_ij/r| and, for a gas particle, β_gas in place of β_low (an expanded gas is not void).
``scheme.surface_gas_volume`` (multiphase) counts each gas neighbour with its volume n0/n_j in ñ and a
(``jcmps.multiphase.volume_weighted_surface_terms``); ``scheme.surface_count`` adds the count rule
(``fragment_rows``). With ``scheme.multiphase`` a wall row with a gas neighbour within re_n borders the gas, not
void, and is a Dirichlet row only where it is sparse (n_i < β_low n0): a side wall beside a gas squeezed to 1.5 n0
read n = 0.94 n0 with a_i > a_max, took p = 0 and emptied the gas's pressure in one step (the piston at 3 m/s,
docs/findings.md).

The free surface itself lies half a spacing beyond the centres of its particles. With ``scheme.surface_pressure =
"extrapolated"`` a fluid surface row takes the pressure of that offset, p_D,i = max(0, −(l0/2) n̂_i·⟨∇p^k⟩_i)
(``surface_pressure``), instead of 0: in a tank at rest p_D = ρ g l0/2 and the bottom reads ρ g H, not
ρ g (H − l0/2); a drop in free fall (∇p ≈ 0) keeps p_D ≈ 0.

``scheme.surface_blend`` replaces the two threshold rules by ramps on the fluid rows that have no solid (wall or
dummy) neighbour within re_n, so that such a row enters the free surface over a range of n and a instead of
flipping at a threshold: φ_i = max(r(β n0 + δ_n n0, β n0 − δ_n n0; n_i) · r(a_max − δ_a, a_max + δ_a; a_i),
r(β_low n0 + δ_n' n0, β_low n0 − δ_n' n0; n_i)), r the linear ramp from 0 to 1 between its first two arguments
(``BLEND_N``, ``BLEND_A``, ``BLEND_SPARSE`` the half-widths δ). A row with 0 < φ_i < 1 stays an unknown of the PPE
with the penalty f_i = φ_i/(1 − φ_i) times its Laplacian diagonal Σ_j a_ij on the diagonal and f_i Σ_j a_ij p_D,i
on the right-hand side: its pressure is the blend (1 − φ_i) p̄_i + φ_i p_D,i of its neighbours' weighted mean p̄_i
and its surface value, a Dirichlet row at φ = 1 (capped at 0.999) and an interior row at φ = 0. The operator stays
symmetric positive definite. Rows below (β_low − δ_n') n0 and the count rule's rows stay Dirichlet rows.

Why not the rows that touch a solid: there the change of the flag is the contact itself, a liquid surface closed
by a wall or a body within a step, and a ramp spreads the impact over the gap's closing. Blending every row
(wall rows included) lowered the plate's void peak from 4.8e5 to 1.5e5 Pa, the liquid impact's acoustic peak
from 1.03 to 0.77 ρ c V, and pushed the wedge's force rate past Wagner's (docs/findings.md, "Wall-pressure
noise"). On the Lobovsky dam break the flags' flips in the bulk were the largest source of the wall pressure's
noise.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import multiphase as mp, operators as ops


def borders_gas(pairs: ops.Pairs, re: float, gas):
    """(N,) bool: the rows with a gas neighbour within ``re``: they border gas, not void."""
    return ops.neighbor_count(pairs, re, gas) > 0


def fragment_rows(pairs: ops.Pairs, re: float, active, bordering, limit: float):
    """Rows that the count rule of the free-surface test (``scheme.surface_count``) takes as free surface.

    few_i = (#{j active : r_ij < re} < limit) and not ``bordering``_i (``borders_gas``: a gas neighbour within re).
    A row with a gas neighbour borders gas, not void: its PPE row couples to the gas rows, and an expanded gas thins
    the count without leaving a void. ``bordering`` = None (single phase) drops the second condition; ``active`` =
    None counts every listed neighbour.
    """
    few = ops.neighbor_count(pairs, re, active) < limit
    return few if bordering is None else few & ~bordering


BLEND_N = 0.03  # half-width of the n/n0 ramp around β
BLEND_A = 0.05  # half-width of the asymmetry ramp around a_max
BLEND_SPARSE = 0.05  # half-width of the n/n0 ramp around β_low


def ramp(x, zero, one):
    """0 at ``zero``, 1 at ``one``, linear between and clipped (either order)."""
    return jnp.clip((x - zero) / (one - zero), 0.0, 1.0)


def extrapolation_sums(p_old, pairs: ops.Pairs, re: float, n0: float) -> dict:
    """The two sums of one block of rows that ``surface_pressure`` needs, over every neighbour within ``re``: the
    asymmetry vector A_i = (1/n0) Σ_j w_ij r_ij/r (``surface_normal``, (rows, 2)) and the uncorrected sum
    G_i = (1/n0) Σ_j (p_j − p_i) w_ij r_ij/r² of the previous pressure (``surface_grad``, (rows, 2)); computed in
    the step's pair-sum pass, so the extrapolation needs no pass of its own."""
    ax, ay = ops.asymmetry_vector(pairs, re, n0)
    w = ops.pair_weights(pairs, re) * pairs.inv_r**2 / n0
    dp = jnp.where(pairs.valid, p_old[pairs.j] - ops.rows(pairs, p_old)[:, None], 0.0) * w
    return {"surface_normal": jnp.stack([ax, ay], axis=1),
            "surface_grad": jnp.stack([jnp.sum(dp * pairs.dx, axis=1), jnp.sum(dp * pairs.dy, axis=1)], axis=1)}


def surface_pressure(normal_sum, grad_sum, l0: float, rows_mask, corr):
    """p_D,i = max(0, −(l0/2) n̂_i·⟨∇p^k⟩_i) on the rows in ``rows_mask`` (0 elsewhere): the pressure half a spacing
    inside the surface, extrapolated along the outward normal n̂_i = −A_i/|A_i|, with the corrected gradient
    ⟨∇p^k⟩_i = C_i G_i of the previous pressure (A_i, G_i from ``extrapolation_sums``; ``corr`` = C, (N, 2, 2), or
    None for d I). Rows with A_i = 0 (no outward direction) take 0."""
    ax, ay = normal_sum[:, 0], normal_sum[:, 1]
    size = jnp.sqrt(ax * ax + ay * ay)
    safe = jnp.where(size > 0, size, 1.0)
    grad = ops.apply_correction(grad_sum[:, 0], grad_sum[:, 1], corr)
    p_d = 0.5 * l0 * (ax * grad[0] + ay * grad[1]) / safe  # −(l0/2) n̂·∇p with n̂ = −A/|A|
    return jnp.where(rows_mask & (size > 0), jnp.maximum(p_d, 0.0), 0.0)


class FreeSurface(eqx.Module):
    """The free-surface test of ``scheme.surface_*`` (see the module docstring)."""

    beta: float = eqx.field(static=True)
    asymmetry: float = eqx.field(static=True)
    beta_low: float = eqx.field(static=True)
    beta_gas: float = eqx.field(static=True)
    count: float = eqx.field(static=True)  # 0: no count rule
    gas_volume: bool = eqx.field(static=True)  # gas neighbours weighted by their volume (multiphase only)
    multiphase: bool = eqx.field(static=True)
    extrapolated: bool = eqx.field(static=True)  # surface rows at p_D (``surface_pressure``), not 0
    blend: bool = eqx.field(static=True, default=False)  # ramps instead of thresholds (the module docstring)

    @classmethod
    def of(cls, scheme):
        return cls(scheme.surface_beta, scheme.surface_asymmetry, scheme.surface_beta_low, scheme.surface_beta_gas,
                   scheme.surface_count, scheme.multiphase and scheme.surface_gas_volume, scheme.multiphase,
                   scheme.surface_pressure == "extrapolated", scheme.surface_blend)

    def values(self, surface, ctx, model, phi=None):
        """The Dirichlet values of the surface rows (and of the blended rows, ``phi`` > 0): p_D
        (``surface_pressure``) on fluid rows, or None (all 0)."""
        if not self.extrapolated:
            return None
        m, geo = ctx.masks, ctx.geo
        rows_mask = (surface if phi is None else surface | (phi > 0)) & m.fluid & ~m.gas
        return surface_pressure(geo["surface_normal"], geo["surface_grad"], model.l0, rows_mask, geo.get("corr"))

    def pair_sums(self, pairs, p_old, model, gas, solid) -> dict:
        """The sums over one block of rows that the test needs besides n_i: ``asym``, ``few``, with ``multiphase``
        ``borders_gas`` (a gas neighbour within re_n), with ``blend``
        ``touches_solid`` (a wall or dummy neighbour within re_n), and with ``extrapolated`` the sums of
        ``extrapolation_sums`` (``asym`` is then |A_i| of its vector)."""
        out = {}
        if self.multiphase:
            out["borders_gas"] = borders_gas(pairs, model.re_n, gas)
        if self.blend:
            out["touches_solid"] = ops.neighbor_count(pairs, model.re_n, solid) > 0
        if self.extrapolated:
            out.update(extrapolation_sums(p_old, pairs, model.re_n, model.n0_n))
        if not self.gas_volume:
            out["asym"] = (jnp.sqrt(jnp.sum(out["surface_normal"] ** 2, axis=1)) if self.extrapolated
                           else ops.asymmetry(pairs, model.re_n, model.n0_n, None))
        if self.count > 0:
            out["few"] = fragment_rows(pairs, model.re_n, None, out.get("borders_gas"), self.count * model.count_n)
        return out

    def terms(self, pairs, geo, m, model):
        """(ñ_i, a_i) of the test."""
        if self.gas_volume:
            # an expanded gas neighbour stands for its larger volume, not for void
            return mp.volume_weighted_surface_terms(pairs, model.re_n, model.n0_n, m.active, m.gas, geo["n_small"],
                                                    1.0 / self.beta_gas)
        return geo["n_small"], geo["asym"]

    def weights(self, pairs, geo, surface, m, model):
        """φ_i of the blended rows (the module docstring), 0 on the Dirichlet rows and off the surface; None
        without ``blend``."""
        if not self.blend:
            return None
        n0 = model.n0_n
        n_test, asym = self.terms(pairs, geo, m, model)
        low = jnp.where(m.gas, self.beta_gas, self.beta_low) * n0
        phi = jnp.maximum(ramp(n_test, (self.beta + BLEND_N) * n0, (self.beta - BLEND_N) * n0)
                          * ramp(asym, self.asymmetry - BLEND_A, self.asymmetry + BLEND_A),
                          ramp(geo["n_small"], low + BLEND_SPARSE * n0, low - BLEND_SPARSE * n0))
        return jnp.where(self.blended_rows(geo, m) & ~surface, jnp.minimum(phi, 0.999), 0.0)

    @staticmethod
    def blended_rows(geo, m):
        """The rows that ``blend`` ramps: fluid rows with no solid neighbour (the module docstring)."""
        return m.fluid & ~geo["touches_solid"]

    def __call__(self, pairs, geo, m, model):
        n_small = geo["n_small"]
        low = jnp.where(m.gas, self.beta_gas, self.beta_low) * model.n0_n
        n_test, asym = self.terms(pairs, geo, m, model)
        surface = m.member & (n_test < self.beta * model.n0_n) & ((asym > self.asymmetry) | (n_small < low))
        if self.multiphase:  # a wall beside a gas borders the gas, not void
            surface = jnp.where(m.wall & geo["borders_gas"], n_small < low, surface)
        if self.blend:  # on the blended rows the ramps take the threshold rows; only the emptiest stay Dirichlet
            emptiest = m.member & (n_small < low - BLEND_SPARSE * model.n0_n)
            surface = jnp.where(self.blended_rows(geo, m), emptiest, surface)
        if self.count > 0:
            # a liquid/wall particle with fewer neighbours than count·N0 (default: fewer than on a flat free
            # surface) is free surface whatever its n: a close neighbour inflates n (w = re/r − 1), not the count
            surface = surface | (m.member & ~m.gas & geo["few"])
        return surface

