"""One semi-implicit MPS time step, as named phases.

Fractional step (Koshizuka & Oka 1996, with the enhancements of Khayyer & Gotoh), each line a phase of ``step``:

1. predict:      u' = u^k + Δt g (fluid),  r* = r^k + Δt u'
2. neighbours:   the neighbour list and pair geometry at r* (one list serves the whole step)
3. pair sums:    n_i, ⟨∇²u^k⟩, the PPE Laplacian weights and what the chosen parts need (``pair_sums``)
4. viscosity:    u* = u' + Δt ν ⟨∇²u^k⟩ (standard Laplacian, no-slip walls)
5. density:      ρ and κ of the PPE rows (``jcmps.scheme.density``)
6. surface:      the free-surface rows, p = 0 or its extrapolated value p_D, or blended in (``jcmps.scheme.surface``)
7. source:       S, HS + ECS or standard (``jcmps.scheme.source``)
8. PPE solve:    −⟨∇·((1/ρ)∇p)⟩ + κ p/Δt² = S/Δt + κ p^k/Δt² (``jcmps.ppe``)
9. projection:   u^{k+1} = u* − Δt ⟨(1/ρ)∇p^{k+1}⟩ (``jcmps.scheme.gradient``)
10. stabilise:   gas Mach cap, collision or dynamic stabilisation (``jcmps.scheme.stabilise``)
11. bodies:      fluid force F = −Σ p n ΔS, body velocity prescribed or V + Δt (g + F/M) (``jcmps.bodies``)
12. advect:      r^{k+1} = r^k + Δt u^{k+1} (+ the particle shifts); fluid leaving the domain is deactivated
13. record:      probes, energies, extremes and blow-up diagnostics (``StepRecord``)

Which variant of each phase runs is chosen once, from the static scheme, by ``jcmps.scheme.parts``; ``step``
itself has no branch on the scheme. Wall and dummy particles move with their prescribed velocity (zero for a fixed
tank), a rigid body's particles with the body's velocity V^{k+1}. The time step Δt is the integrator's
(``jcmps.integrate``).

Hook for timing phases: ``step(..., upto=NAME)`` returns the step's ``Context`` (every quantity computed so far)
after the phase ``NAME`` of ``PHASES`` instead of the new state, so a benchmark can compile and time a prefix of the
step (``benchmarks/step.py``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import eos, neighbors, operators as ops, ppe
from .bodies import body_peaks, move_bodies
from .model import Model, StepRecord
from .multiphase import neighbourhood_strain, particle_area, phase_areas
from .particles import DUMMY, FLUID, INACTIVE, WALL, Physics, State
from .probes import probe_pressures, region_values, surge_front
from .scheme import StepScheme, parts

PHASES = ("predict", "neighbours", "pair_sums", "viscosity", "density", "surface", "source", "ppe_solve",
          "projection", "stabilise", "bodies", "advect")


class Masks(NamedTuple):
    """Particle classes of the step's start."""

    fluid: jax.Array
    active: jax.Array
    member: jax.Array  # particles that carry a pressure: fluid and wall
    solid: jax.Array  # wall and dummy
    wall: jax.Array
    dummy: jax.Array
    gas: jax.Array  # fluid particles of a gas phase (all False in a single-phase scheme)


class Context(NamedTuple):
    """What the phases of one step share."""

    masks: Masks
    dt: jax.Array
    pos_star: jax.Array
    nl: neighbors.NeighborList
    pairs: ops.Pairs
    geo: dict[str, jax.Array]
    vel_star: jax.Array
    kappa0: jax.Array


def particle_masks(state: State, model: Model) -> Masks:
    """The ``Masks`` of ``state``: its particles by kind, and the gas phases' fluid particles."""
    kind = state.kind
    fluid = kind == FLUID
    gas = fluid & jnp.isin(state.phase, jnp.array(model.gas_phases, dtype=jnp.int32)) if model.scheme.multiphase \
        else jnp.zeros_like(fluid)
    return Masks(fluid=fluid, active=kind != INACTIVE, member=fluid | (kind == WALL),
                 solid=(kind == WALL) | (kind == DUMMY), wall=kind == WALL, dummy=kind == DUMMY, gas=gas)


def pair_sums(pairs: ops.Pairs, vel, p_old, model: Model, sch: StepScheme, m: Masks) -> dict[str, jax.Array]:
    """The per-row sums of the step that need only the predicted geometry, u^k and p^k, in one pass over a block
    of rows:

    ``lap_u`` (rows, 2) ⟨∇²u^k⟩ (standard Laplacian, re_ppe, fluid and wall neighbours); ``n_small`` n_i at re_n
    and ``n_ppe`` at re_ppe (active neighbours); ``lap_w`` (rows, K) the PPE Laplacian weights L_ij (fluid and
    wall neighbours: HL (5 − d) s_HL re/r³ or standard 2d/(λ n0) w); and what the parts ask for: the free-surface
    terms (``asym``, ``few``, the extrapolation's sums of p^k), ``dndt_now`` (Dn/Dt)[u^k] for ECS, ``corr`` the GC
    matrix C_i (rows, 2, 2).

    The list holds active particles only (``neighbors.build``), so the sums over active neighbours need no mask.
    """
    lam = model.lam_ppe * model.l0**2
    out = {
        "lap_u": jnp.stack([ops.laplacian_standard(vel[c], pairs, model.re_ppe, model.n0_ppe, lam, m.member)
                            for c in range(2)], axis=1),
        "n_small": ops.number_density(pairs, model.re_n, None),
        "n_ppe": ops.number_density(pairs, model.re_ppe, None),
        "lap_w": ops.hl_weights(pairs, model.re_ppe, model.n0_ppe, model.hl_scale, m.member) if sch.laplacian == "hl"
        else (2 * ops.DIM / (lam * model.n0_ppe)) * ops.pair_weights(pairs, model.re_ppe, m.member),
        **sch.surface.pair_sums(pairs, p_old, model, m.gas, m.solid),
        **sch.gradient.pair_sums(pairs, model),
    }
    if sch.source.needs_rate_now:
        out["dndt_now"] = ops.dndt_hs(pairs, vel, model.re_ppe, None)
    return out


def solve_pressure(sch: StepScheme, ctx: Context, surface, rho, kappa, source, state: State, model: Model):
    """(p^{k+1}, the solve's report, the system) from the PPE (``jcmps.ppe.assemble`` / ``solve``) with the surface
    rows at their Dirichlet values (``FreeSurface.values``: 0 or p_D); p clipped at 0 where the scheme says so."""
    m = ctx.masks
    phi = sch.surface.weights(ctx.pairs, ctx.geo, surface, m, model)
    p_d = sch.surface.values(surface, ctx, model, phi)
    system = ppe.assemble(ctx.geo["lap_w"], ctx.pairs.j, m.member, surface, rho, kappa, source, state.p, ctx.dt,
                          sch.closed_compatibility, p_d, None if phi is None else phi / (1.0 - phi))
    # aggregates of the multigrid preconditioner: the cells of pos_star, as the neighbour build binned them
    sol = ppe.solve(system, ctx.pairs.j, state.p, model.solver, ctx.nl.cell_xy, model.grid.shape)
    p = sol.p if p_d is None else jnp.where(system.unknown, sol.p, jnp.where(m.member & surface, p_d, 0.0))
    return (jnp.maximum(p, 0.0) if sch.clip_negative_pressure else p), sol, system


def step(state: State, phys: Physics, model: Model, dt: jax.Array | float, upto: str | None = None
         ) -> tuple[State, StepRecord] | dict[str, Any]:
    """Advance ``state`` by one time step of length ``dt`` (see the module docstring for the phases)."""
    sch, phase = parts(model.scheme), state.phase
    done = {}

    def reached(name: str, **values) -> bool:
        done.update(values)
        return name == upto

    m = particle_masks(state, model)
    vel_pred = jnp.where(m.fluid, state.vel + dt * phys.gravity[:, None], state.vel)                 # predict
    pos_star = state.pos + dt * vel_pred
    if reached("predict", masks=m, pos_star=pos_star, vel_pred=vel_pred):
        return done
    nl = neighbors.build(pos_star, m.active, model.grid, model.re_max)                               # neighbours
    pairs = ops.pair_geometry(pos_star, nl.idx)  # whole list: for the terms that are not summed block by block
    if reached("neighbours", nl=nl, pairs=pairs):
        return done
    geo = ops.map_rows(lambda pb: pair_sums(pb, state.vel, state.p, model, sch, m), pos_star, nl.idx,      # pair sums
                       rows=model.pair_rows)
    if reached("pair_sums", geo=geo):
        return done
    vel_star = jnp.where(m.fluid, vel_pred + dt * phys.nu[phase] * geo["lap_u"].T, vel_pred)       # viscosity
    rho0 = phys.rho[phase]
    kappa0 = eos.compressibility(1.0 / (rho0 * phys.cs[phase] ** 2), state.p, phase, phys, model.adiabatic)
    ctx = Context(m, dt, pos_star, nl, pairs, geo, vel_star, kappa0)
    if reached("viscosity", vel_star=vel_star):
        return done
    rho, kappa = sch.density(pairs, rho0, ctx.kappa0, m, model)                                      # density
    if reached("density", rho=rho, kappa=kappa):
        return done
    surface = sch.surface(pairs, geo, m, model)                                                      # surface
    if reached("surface", surface=surface):
        return done
    source = sch.source(ctx, state, phys, model)                                                     # source
    if reached("source", source=source):
        return done
    p, sol, system = solve_pressure(sch, ctx, surface, rho, kappa, source, state, model)             # PPE solve
    if reached("ppe_solve", p=p, sol=sol, system=system):
        return done
    vel_new = sch.gradient(p, rho, ctx, state, phys, model)                                          # projection
    if reached("projection", vel_new=vel_new):
        return done
    vel_new = sch.stabilise.velocities(vel_new, ctx, state, phys, phase, rho0, model)                # stabilise
    if reached("stabilise", vel_new=vel_new):
        return done
    vel_new, force, body_vel, body_pos = move_bodies(state, p, vel_new, phys.gravity, model.bodies, dt)  # bodies
    if reached("bodies", vel_new=vel_new, force=force):
        return done
    new = advect(state, vel_new, p, body_vel, body_pos, ctx, surface, sch, model)                    # advect
    if reached("advect", new=new):
        return done
    return new, record(state, new, sol, ctx, surface, force, phys, model)                            # record


def advect(state: State, vel_new, p, body_vel, body_pos, ctx: Context, surface, sch: StepScheme, model: Model
           ) -> State:
    """r^{k+1} = r^k + Δt u^{k+1} plus the scheme's shift; fluid that leaves the domain (or, where the scheme says
    so, gas inside a wall layer) becomes inactive with zero velocity and pressure and is counted."""
    m, dt = ctx.masks, ctx.dt
    pos_new = sch.stabilise.shift(state.pos + dt * vel_new, ctx, surface, model)
    left = m.fluid & ~neighbors.inside(pos_new, model.grid)
    left = left | sch.stabilise.gas_in_walls(ctx, state.kind, model)
    kind_new = jnp.where(left, INACTIVE, state.kind)
    vel_new = jnp.where(left, 0.0, vel_new)
    p = jnp.where(kind_new == INACTIVE, 0.0, p)
    new = State(pos=pos_new, vel=vel_new, p=p, kind=kind_new, phase=state.phase, time=state.time + dt,
                step=state.step + 1, n_left=state.n_left + jnp.sum(left).astype(jnp.int32), anchor=state.anchor,
                body=state.body, normal=state.normal, body_pos=body_pos, body_vel=body_vel)
    return new


def record(state: State, new: State, sol: ppe.PPESolution, ctx: Context, surface, force, phys: Physics,
           model: Model) -> StepRecord:
    """What one step reports (``StepRecord``), read at the new state."""
    m, geo, nl = ctx.masks, ctx.geo, ctx.nl
    phase, kind = state.phase, state.kind
    p, pos_new, vel_new, body_pos = new.p, new.pos, new.vel, new.body_pos
    fluid_new = new.kind == FLUID
    area = particle_area(geo["n_ppe"], model.n0_ppe, model.l0, model.hs_scale)
    interior = m.fluid & ~m.gas & ~surface
    n_interior = jnp.sum(interior)
    speed = jnp.sqrt(jnp.sum(vel_new**2, axis=0))
    mass = jnp.where(fluid_new, phys.rho[phase] * model.l0**2, 0.0)
    n_small = geo["n_small"]
    return StepRecord(
        time=new.time,
        probes=probe_pressures(model.probes, pos_new, p, m.member & (new.kind != INACTIVE), body_pos, state.body,
                               jnp.where(kind == WALL, jnp.hypot(state.normal[0], state.normal[1]), 0.0),
                               model.l0),
        regions=region_values(model.regions, pos_new, p, area, phase, fluid_new),
        phase_area=phase_areas(area, phase, fluid_new, model.n_phases),
        phase_count=jnp.stack([jnp.sum(fluid_new & (phase == k)) for k in range(model.n_phases)]).astype(jnp.int32),
        front=surge_front(pos_new, fluid_new & ~m.gas),
        cg_iters=sol.iters,
        residual=sol.residual,
        initial_residual=sol.initial_residual,
        converged=sol.converged,
        n_fluid=jnp.sum(fluid_new).astype(jnp.int32),
        mean_n_ratio=jnp.sum(jnp.where(interior, n_small, 0.0)) / jnp.maximum(n_interior, 1) / model.n0_n,
        max_speed=jnp.max(jnp.where(fluid_new, speed, 0.0)),
        momentum_x=jnp.sum(mass * vel_new[0]),
        momentum_y=jnp.sum(mass * vel_new[1]),
        kinetic_energy=0.5 * jnp.sum(mass * speed**2),
        potential_energy=-jnp.sum(mass * (phys.gravity @ pos_new)),
        fastest=jnp.argmax(jnp.where(fluid_new, speed, 0.0)).astype(jnp.int32),
        finite=jnp.all(jnp.isfinite(p)) & jnp.all(jnp.isfinite(pos_new)) & jnp.all(jnp.isfinite(vel_new)),
        cell_overflow=nl.cell_overflow,
        list_overflow=nl.list_overflow,
        max_cell_count=nl.max_cell_count,
        max_neighbors=nl.max_count,
        body_force=force,
        body_pos=body_pos,
        body_vel=new.body_vel,
        body_peak=body_peaks(p, state, len(model.bodies)),
        p_max=jnp.max(jnp.where(m.member, p, -jnp.inf)),
        **blowup_diagnostics(n_small / (model.n0_n * reference_density_ratio(p, ctx, state, phys, model)), m.fluid,
                             surface, p, pos_new, vel_new),
        dt_ratio=ctx.dt / phys.dt,
    )


def reference_density_ratio(p, ctx: Context, state: State, phys: Physics, model: Model):
    """n_ref/n0 of each particle for the pile-up and void checks, at the new pressures: 1 in a single phase; for a
    gas particle its EOS number density, 1 + ε_i/s (a gas squeezed to a third of its volume is not piled up); for
    any other particle that of its neighbourhood, 1 + ε̄_i/s with ε̄_i = Σ_j w_ij ε_j / Σ_j w_ij over its
    neighbours within re_n (ε = 0 but on gas particles): a liquid particle beside a squeezed gas counts the gas's
    closer particles."""
    if not model.scheme.multiphase:
        return 1.0
    gas = ctx.masks.gas
    eps = jnp.where(gas, eos.strain(p, ctx.kappa0, state.phase, phys, model.adiabatic), 0.0)
    mean = neighbourhood_strain(ctx.pairs, model.re_n, eps)
    return jnp.maximum(1.0 + jnp.where(gas, eps, mean) / model.hs_scale, 0.05)


def blowup_diagnostics(n_ratio, fluid, surface, p, pos, vel) -> dict[str, jax.Array]:
    """The StepRecord fields the blow-up check reads: the n_i/n0 range of fluid particles (max over all, min over
    those off the free surface with neighbours) and the particles holding it; the particles with a non-finite
    pressure, position or velocity (count, first index or -1, bits 1/2/4 = which of p/position/velocity)."""
    hi = jnp.where(fluid, n_ratio, -jnp.inf)
    lo = jnp.where(fluid & ~surface & (n_ratio > 0), n_ratio, jnp.inf)
    bad_p, bad_x = ~jnp.isfinite(p), ~jnp.all(jnp.isfinite(pos), axis=0)
    bad_v = ~jnp.all(jnp.isfinite(vel), axis=0)
    bad = bad_p | bad_x | bad_v
    return dict(
        n_ratio_max=jnp.max(hi), n_ratio_min=jnp.min(lo),
        n_max_particle=jnp.argmax(hi).astype(jnp.int32), n_min_particle=jnp.argmin(lo).astype(jnp.int32),
        nonfinite_count=jnp.sum(bad).astype(jnp.int32),
        nonfinite_particle=jnp.where(jnp.any(bad), jnp.argmax(bad), -1).astype(jnp.int32),
        nonfinite_quantity=(jnp.any(bad_p) * 1 + jnp.any(bad_x) * 2 + jnp.any(bad_v) * 4).astype(jnp.int32),
    )
