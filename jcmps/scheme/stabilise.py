"""What keeps particles apart and regular after the projection.

* dynamic stabilisation (``scheme.dynamic_stabilisation``, Tsuruta, Khayyer & Gotoh 2013): pairs that the new
  velocities would bring closer than d l0 are set back to that distance along their direction
  (``dynamic_stabilisation``); a gas particle's share of d follows its EOS spacing (``gas_spacing``), so a gas
  compressed by its pressure is not pushed back to the liquid's spacing;
* collision (``scheme.collision``): a pairwise impulse between approaching particles closer than
  ``collision_distance`` l0 (``collide``);
* the gas Mach cap (``scheme.gas_speed_limit``, multiphase): a gas particle moves at most M × its sound speed;
* the optimised particle shift of the liquid (``scheme.liquid_shifting``, ``optimised_shift``, after Khayyer,
  Gotoh & Shimizu 2017): the positions after the step, full in the bulk, tangential near the free surface, none
  on splashes;
* the Fickian particle shift (``scheme.shifting``, ``jcmps.multiphase.shift``) of the positions, off the free
  surface;
* gas in walls (``scheme.drop_gas_in_walls``, multiphase): a gas particle within l0 of a dummy particle has
  crossed a wall's particle layer and leaves the fluid.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import eos, multiphase as mp, operators as ops
from ..particles import DUMMY


def collide(vel, pairs: ops.Pairs, fluid, solid, mass, distance, restitution):
    """Pairwise collision: for approaching pairs with r < distance, particle i takes the share
    (1 + e) m_j/(m_i + m_j) of the normal approach speed (one half for equal masses, almost none for a liquid
    particle struck by a gas particle), or (1 + e) of it against a wall/dummy (infinite mass). ``mass`` is any
    per-particle quantity proportional to the mass (ρ0: equal volumes). All pairs act at once (gather only).
    Returns the velocity after the impulses, (2, rows of ``pairs``)."""
    m = pairs.valid & (pairs.r < distance) & ops.rows(pairs, fluid)[:, None] & (fluid | solid)[pairs.j]
    ex, ey = pairs.dx * pairs.inv_r, pairs.dy * pairs.inv_r
    ui, vi = ops.rows(pairs, vel[0]), ops.rows(pairs, vel[1])
    du = vel[0][pairs.j] - ui[:, None]
    dv = vel[1][pairs.j] - vi[:, None]
    approach = du * ex + dv * ey  # < 0 when approaching
    mj = mass[pairs.j]
    share = jnp.where(solid[pairs.j], 1.0 + restitution,
                      (1.0 + restitution) * mj / (ops.rows(pairs, mass)[:, None] + mj))
    imp = jnp.where(m & (approach < 0), share * approach, 0.0)
    return jnp.stack([ui + jnp.sum(imp * ex, axis=1), vi + jnp.sum(imp * ey, axis=1)])


def gas_spacing(strain, gas):
    """ℓ_i/l0 (N,): 1/(1 + ε_i) for a gas particle at the EOS strain ε_i = ρ/ρ0 − 1 of its pressure, 1 for every
    other particle. It is the spacing of a gas compressed by ε along one direction (a film squeezed between a front
    and a wall), the closest its EOS allows: the isotropic 1/√(1 + ε) pushed such a film apart and the liquid
    impact's pocket missed its EOS by 53 % (12 % with this; docs/findings.md)."""
    return jnp.where(gas, 1.0 / jnp.maximum(1.0 + strain, 0.05), 1.0)


def dynamic_stabilisation(pos, vel, dt, pairs: ops.Pairs, fluid, solid, mass, distance):
    """Dynamic stabilisation (Tsuruta, Khayyer & Gotoh 2013): the velocity change of each row,
    Δu_i = −(1/Δt) Σ_j μ_ij (√(d_ij² − r⊥²) − r∥) e_ij over the pairs whose new separation r'_ij = r'_j − r'_i,
    r' = r^k + Δt u (``pos``, ``vel``), is shorter than d_ij: ``distance`` itself, or, where it is a per-particle
    array d_i (N,), the pair's mean (d_i + d_j)/2; e_ij is the pair's direction in ``pairs``
    (before the pressure step), r∥ = r'_ij·e_ij and r⊥ = |r'_ij − r∥ e_ij|, so the correction restores |r'_ij| = d
    along e_ij. μ_ij = m_j/(m_i + m_j) between fluid particles (pairwise antisymmetric: momentum is conserved),
    1 against a wall or dummy particle (it does not move). Rows that are not fluid get 0. ``mass``: any quantity
    proportional to the particle mass (ρ0: equal volumes). Returns (rows of ``pairs``, 2)."""
    xi, yi = ops.rows(pairs, pos[0]), ops.rows(pairs, pos[1])
    rx = pos[0][pairs.j] - xi[:, None]
    ry = pos[1][pairs.j] - yi[:, None]
    ex, ey = pairs.dx * pairs.inv_r, pairs.dy * pairs.inv_r
    par = rx * ex + ry * ey
    perp2 = jnp.maximum(rx * rx + ry * ry - par * par, 0.0)
    if jnp.ndim(distance) > 0:
        distance = 0.5 * (ops.rows(pairs, distance)[:, None] + distance[pairs.j])
    close = (pairs.valid & ops.rows(pairs, fluid)[:, None] & (fluid | solid)[pairs.j]
             & (rx * rx + ry * ry < distance**2))
    gap = jnp.where(close, jnp.sqrt(jnp.where(close, distance**2 - perp2, 1.0)) - par, 0.0)
    mj = mass[pairs.j]
    share = jnp.where(solid[pairs.j], 1.0, mj / (ops.rows(pairs, mass)[:, None] + mj))
    push = share * gap / dt
    return -jnp.stack([jnp.sum(push * ex, axis=1), jnp.sum(push * ey, axis=1)], axis=1)


def optimised_shift(pairs: ops.Pairs, re: float, n0: float, l0: float, include, alpha: float, max_shift: float):
    """Optimised particle shifting (after Khayyer, Gotoh & Shimizu 2017), in MPS form, for the rows of ``pairs``:

    δr_i = −α l0² (d/n0) Σ_j [1 + 0.2 (w_ij/w(l0))⁴] w_ij r_ij/r² over the neighbours in ``include``, then by the
    smallest eigenvalue λ_i of the normalised moment matrix d (1/n0) Σ_j w_ij e_ij ⊗ e_ij (1 in the bulk):
    λ < 0.6 (a splash) no shift, 0.6 ≤ λ < 0.85 (near the free surface) its tangential part (I − n̂ n̂) δr with
    n̂ = −Σ_j w_ij e_ij/|…| the outward normal, above the full δr; each |δr_i| at most ``max_shift`` l0.
    Returns (rows, 2)."""
    w = ops.pair_weights(pairs, re, include)
    ex, ey = pairs.dx * pairs.inv_r, pairs.dy * pairs.inv_r
    f = 1.0 + 0.2 * (w / (re / l0 - 1.0)) ** 4
    gx = ops.DIM / n0 * jnp.sum(f * w * ex * pairs.inv_r, axis=1)
    gy = ops.DIM / n0 * jnp.sum(f * w * ey * pairs.inv_r, axis=1)
    dx, dy = -alpha * l0 * l0 * gx, -alpha * l0 * l0 * gy
    mxx = ops.DIM / n0 * jnp.sum(w * ex * ex, axis=1)
    mxy = ops.DIM / n0 * jnp.sum(w * ex * ey, axis=1)
    myy = ops.DIM / n0 * jnp.sum(w * ey * ey, axis=1)
    lam = 0.5 * (mxx + myy) - jnp.sqrt(0.25 * (mxx - myy) ** 2 + mxy**2 + 1e-30)
    nx, ny, _ = ops.outward_normal(pairs, re, include)
    normal = dx * nx + dy * ny
    tangential = lam < 0.85
    dx = jnp.where(tangential, dx - normal * nx, dx)
    dy = jnp.where(tangential, dy - normal * ny, dy)
    keep = lam >= 0.6
    dx, dy = jnp.where(keep, dx, 0.0), jnp.where(keep, dy, 0.0)
    length = jnp.sqrt(dx * dx + dy * dy)
    limit = max_shift * l0
    factor = jnp.where(length > limit, limit / jnp.where(length > 0, length, 1.0), 1.0)
    return jnp.stack([dx * factor, dy * factor], axis=1)


class Stabilisation(eqx.Module):
    """The stabilising terms of ``scheme`` (see the module docstring); a term at 0 or off is not traced."""

    dynamic: bool = eqx.field(static=True)
    ds_distance: float = eqx.field(static=True)
    ds_gas_spacing: bool = eqx.field(static=True)  # multiphase: d follows each gas particle's EOS spacing
    collision: bool = eqx.field(static=True)
    collision_distance: float = eqx.field(static=True)
    restitution: float = eqx.field(static=True)
    gas_speed_limit: float = eqx.field(static=True)  # 0: off
    shifting: float = eqx.field(static=True)  # α; 0: off
    shifting_phases: str = eqx.field(static=True)  # "gas" or "fluid"
    shifting_max: float = eqx.field(static=True)
    liquid_shifting: float = eqx.field(static=True)  # α of the optimised shift of the liquid; 0: off
    drop_gas_in_walls: bool = eqx.field(static=True)

    @classmethod
    def of(cls, scheme):
        mph = scheme.multiphase
        return cls(scheme.dynamic_stabilisation, scheme.ds_distance, mph, scheme.collision, scheme.collision_distance,
                   scheme.restitution,
                   scheme.gas_speed_limit if mph else 0.0, scheme.shifting, scheme.shifting_phases,
                   scheme.shifting_max, scheme.liquid_shifting, mph and scheme.drop_gas_in_walls)

    def velocities(self, vel_new, ctx, state, phys, phase, rho0, model):
        """The Mach cap on gas particles, then the dynamic stabilisation (with a gas, at the pair distance
        d (ℓ_i + ℓ_j)/2 of ``gas_spacing`` at p^k) or the collision impulses."""
        m = ctx.masks
        if self.gas_speed_limit > 0:
            # choked escape: |u| ≤ c_g at the throat (the square root taken above the cap only: a particle at rest
            # keeps a finite derivative)
            sq = jnp.sum(vel_new**2, axis=0)
            cap = self.gas_speed_limit * phys.cs[phase]
            over = m.gas & (sq > cap**2)
            vel_new = vel_new * jnp.where(over, cap / jnp.sqrt(jnp.where(over, sq, cap**2)), 1.0)
        if self.dynamic:
            dist = self.ds_distance * model.l0
            if self.ds_gas_spacing:
                strain = eos.strain(state.p, ctx.kappa0, state.phase, phys, model.adiabatic)
                dist = dist * gas_spacing(strain, m.gas)
            pos_new = state.pos + ctx.dt * vel_new
            du = ops.map_rows(lambda pb: dynamic_stabilisation(pos_new, vel_new, ctx.dt, pb, m.fluid, m.solid, rho0,
                                                               dist), ctx.pos_star, ctx.nl.idx, rows=model.pair_rows)
            vel_new = vel_new + du.T
        if self.collision:
            dist = self.collision_distance * model.l0
            collided = ops.map_rows(lambda pb: collide(vel_new, pb, m.fluid, m.solid, rho0, dist,
                                                       self.restitution).T, ctx.pos_star, ctx.nl.idx,
                                    rows=model.pair_rows)
            vel_new = jnp.where(m.fluid, collided.T, vel_new)
        return vel_new

    def shift(self, pos_new, ctx, surface, model):
        """r^{k+1} + δr on fluid particles off the free surface (the gas only, unless shifting_phases = fluid)."""
        m = ctx.masks
        if self.liquid_shifting > 0:
            liquid = m.fluid & ~m.gas
            include = m.active & ~m.gas
            delta = ops.map_rows(lambda pb: optimised_shift(pb, model.re_n, model.n0_n, model.l0, include,
                                                            self.liquid_shifting, self.shifting_max),
                                 pos_new, ctx.nl.idx, rows=model.pair_rows)
            pos_new = pos_new + jnp.where(liquid, delta.T, 0.0)
        if self.shifting <= 0:
            return pos_new
        shifted = m.fluid & ~surface & (m.gas if self.shifting_phases == "gas" else True)
        delta = mp.shift(ctx.pairs, model.re_n, model.n0_n, model.l0, m.active, self.shifting, self.shifting_max)
        return pos_new + jnp.where(shifted, delta, 0.0)

    def gas_in_walls(self, ctx, kind, model):
        """Gas particles within l0 of a dummy particle (False everywhere when the option is off)."""
        m = ctx.masks
        if not self.drop_gas_in_walls:
            return jnp.zeros_like(m.fluid)
        pairs = ctx.pairs
        in_wall = jnp.any(pairs.valid & (pairs.r < model.l0) & (kind[pairs.j] == DUMMY), axis=1)
        return m.fluid & m.gas & in_wall
