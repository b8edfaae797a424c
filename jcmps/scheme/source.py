"""The PPE source S (1/s): what the pressure must remove from the predicted flow.

* ``HSSource`` (Khayyer & Gotoh 2009, 2011): S_i = (s/n0)(Dn/Dt)*_i [+ ECS_i], with (Dn/Dt)* the HS rate of the
  number density at u*, ECS the error-compensating term against n_ref (n0; a gas particle's EOS band edge with
  ``scheme.gas_ecs``), optionally γ_g s (n − n_ref)/(n0 Δt) on gas rows (``scheme.gas_density_relaxation``) and,
  with ``scheme.interface_source = "phase"``, liquid rows that count their own phase only
  (``jcmps.multiphase.phase_source_terms``).
* ``StandardSource`` (Koshizuka & Oka 1996): S_i = γ (n*_i − n0)/(n0 Δt).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import eos, multiphase as mp, operators as ops, ppe


class StandardSource(eqx.Module):
    """S_i = γ (n*_i − n0)/(n0 Δt) at the predicted positions."""

    relaxation: float = eqx.field(static=True)
    needs_rate_now = False

    def __call__(self, ctx, state, phys, model):
        return ppe.source_standard(ctx.geo["n_ppe"], model.n0_ppe, ctx.dt, self.relaxation)


class HSSource(eqx.Module):
    """The higher-order source with ECS and the gas terms (see the module docstring)."""

    ecs: bool = eqx.field(static=True)
    phase_rows: bool = eqx.field(static=True)  # liquid rows count their own phase (multiphase)
    gas_band: str | None = eqx.field(static=True)  # whose pressures set the gas EOS band; None: no gas ECS
    gas_relaxation: float = eqx.field(static=True)  # γ_g (0: off)

    @classmethod
    def of(cls, scheme):
        mph = scheme.multiphase
        band = scheme.gas_ecs_band if mph and scheme.gas_ecs and (scheme.ecs or scheme.gas_density_relaxation) \
            else None
        return cls(scheme.ecs, mph and scheme.interface_source == "phase", band,
                   scheme.gas_density_relaxation if mph else 0.0)

    @property
    def needs_rate_now(self) -> bool:
        """Whether the step's pair sums must include (Dn/Dt)[u^k] for ECS (the phase rows compute their own)."""
        return self.ecs and not self.phase_rows

    def __call__(self, ctx, state, phys, model):
        m, geo, pairs, dt = ctx.masks, ctx.geo, ctx.pairs, ctx.dt
        n_ppe = geo["n_ppe"]
        if self.phase_rows:
            # liquid rows measure the liquid's compression, not the gas's beside it
            dndt_star, dndt_now, n_src = mp.phase_source_terms(pairs, ctx.vel_star, state.vel if self.ecs else None,
                                                               model.re_ppe, model.n0_ppe, m.active, m.gas,
                                                               m.fluid & ~m.gas, n_ppe)
        else:
            dndt_star = ops.map_rows(lambda pb: ops.dndt_hs(pb, ctx.vel_star, model.re_ppe, None), ctx.pos_star,
                                     ctx.nl.idx, rows=model.pair_rows)
            dndt_now = geo["dndt_now"] if self.ecs else None
            n_src = n_ppe
        n_ref = None
        if self.gas_band is not None:
            def strain(p):  # each row's EOS strain at the pressures p (rows)
                return eos.strain(p, ctx.kappa0, state.phase, phys, model.adiabatic)

            band = mp.ecs_band_reference(n_ppe, state.p, pairs, model.re_n,
                                         mp.band_members(self.gas_band, m.member, m.gas), strain, model.n0_ppe,
                                         phys.ecs_bounds, model.hs_scale)
            n_ref = jnp.where(m.gas, band, model.n0_ppe)
        source = ppe.source_hs(dndt_star, n_src, dndt_now, model.n0_ppe, dt, self.ecs, n_ref, model.hs_scale)
        if self.gas_relaxation > 0:  # gas rows pulled towards their EOS band
            source = source + mp.gas_relaxation(n_src, n_ref, m.gas, model.n0_ppe, dt, self.gas_relaxation,
                                                model.hs_scale)
        return source
