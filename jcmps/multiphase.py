"""Multiphase terms: first-order density smoothing (FDS), the gas ECS band and phase volumes.

All of them are compiled only when ``Scheme.multiphase`` is on; a single-phase scene traces none of this.

* **FDS** (density smoothing at the interface, [recon]): at a fluid particle with neighbours of another phase,
  ρ̃_i is the value at r_i of the first-order moving-least-squares fit ρ ≈ a + b·(r − r_i) to the reference
  densities ρ0_j of i and its fluid neighbours, weights W = (1 − r/re)². Where the 3 × 3 moment matrix is
  ill-conditioned the zeroth-order (Shepard) average Σ W ρ0_j / Σ W is used. ρ̃ is clipped to the range of the
  neighbourhood's densities. Mass and ρ0 of each particle are unchanged; ρ̃ enters the variable-density Laplacian
  weight 2/(ρ̃_i + ρ̃_j) and the pressure acceleration −∇p/ρ̃_i.
* **Gas ECS** ([paper: idea; recon: form]): the admissible number density of a gas particle is the band
  n_min,i = n0 (1 + ε_i(p̂_min,i))(1 − δ_min), n_max,i = n0 (1 + ε_i(p̂_max,i))(1 + δ_max), with p̂_min/max the
  smallest/largest p^k over i and its neighbours and ε(p) the EOS strain (κ p, κ = 1/(ρ0 Cs²), for the linear
  EOS; ``jcmps.eos`` for the adiabatic one). ECS acts only outside the band, against the
  violated edge (``jcmps.ppe.ecs`` with n_ref = that edge), so it is continuous in δ_min, δ_max and in Cs.
* **Particle shifting** (Fickian, after Lind et al. 2012, J. Comput. Phys. 231): δr_i = −α l0² ⟨∇C⟩_i with the
  concentration C = n/n0 and ⟨∇C⟩_i = (d/n0) Σ_j r_ij w_ij / r² over every particle (fluid of either phase, wall,
  dummy) within re: zero on a regular lattice, pointing towards crowded neighbours, so the shift evens out the
  distribution without moving particles into walls or the other phase. |δr_i| ≤ δ_max l0.
* **Mixture compressibility at the interface** (``scheme.mixture_kappa``, Wood's equation for a mixture,
  1/(ρ c²) = Σ_k α_k /(ρ_k c_k²)): at a fluid particle with neighbours of another phase, κ̃_i is the Shepard
  average Σ_j W_ij κ_j / Σ_j W_ij over i (W = 1) and its fluid neighbours, W = (1 − r/re)², the volume fraction
  of each phase in the particle's neighbourhood standing for α_k. Without it, a liquid row whose neighbourhood
  contains compressed gas particles reads the gas compression as its own and, with κ_l ≪ κ_g, answers with a
  liquid-scale pressure that pushes the liquid front into the gas.
* **Volume-weighted free-surface test** (``scheme.surface_gas_volume``): the count test n_i < β n0 and the
  asymmetry |(1/n0) Σ w_ij e_ij| take a liquid particle facing an *expanded* gas (fewer gas particles per area)
  for a free surface, and set p = 0 inside a pressurised gas film. Weighting each gas neighbour by its volume
  relative to the lattice, V_j = n0/n_j (capped at 1/β_gas), gives ñ_i = Σ_j V_j w_ij and
  |(1/n0) Σ_j V_j w_ij e_ij|, which see the gas as the continuum it represents; void still has no particles.
* **Phase-consistent source at liquid rows** (``scheme.interface_source = "phase"``): the HS source of a liquid
  row should measure the compression of the liquid, not of the gas beside it. With the full sum, a liquid row next
  to a gas at rest counts the gas it moves towards as its own compression, and with κ_l ≪ κ_g answers with a
  liquid-scale pressure, Δp ≈ (ρ_l/2) l0 V/Δt. Here, at a liquid row i,
  (Dn/Dt)_i = −Σ_{j ∉ gas} (re/r³)(r_ij · u_ij) (liquid, wall and dummy neighbours: zero for any rigid motion of
  the liquid, whatever the gas does) and, for ECS, n_i = Σ_{j ∉ gas} w_ij + Σ_{j ∈ gas} w_ij n0/n_j (a gas
  neighbour stands for its volume, so a lattice interface with the gas at rest gives n0 exactly and a uniformly
  compressed gas approximately n0). Gas rows keep the full sums (their compression is real and enters the EOS
  through κ_g), and so do wall rows (a wall must not let gas through).
* **Phase area**: the area (2D volume) of a particle is l0² / (1 + s (n_i/n0 − 1)); summed per phase it tracks
  each phase's volume.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import operators as ops
from .ppe import relaxation_term


def smoothed_density(pairs: ops.Pairs, rho0, fluid, re: float):
    """FDS density ρ̃ (N,): MLS first-order fit of ρ0 over i and its fluid neighbours, Shepard fallback.

    Particles without a neighbour of another phase keep ρ0 exactly (the fit of a constant is that constant).
    """
    m = ops.within(pairs, re, fluid)
    w = jnp.where(m, (1.0 - pairs.r / re) ** 2, 0.0)
    rj = rho0[pairs.j]
    x, y = pairs.dx, pairs.dy
    # moments including the particle itself (r = 0, W = 1)
    s0 = 1.0 + jnp.sum(w, 1)
    sx, sy = jnp.sum(w * x, 1), jnp.sum(w * y, 1)
    sxx, sxy, syy = jnp.sum(w * x * x, 1), jnp.sum(w * x * y, 1), jnp.sum(w * y * y, 1)
    f0 = rho0 + jnp.sum(w * rj, 1)
    fx, fy = jnp.sum(w * x * rj, 1), jnp.sum(w * y * rj, 1)
    # a = value at r_i from the 3x3 normal equations [[s0, sx, sy], [sx, sxx, sxy], [sy, sxy, syy]]
    c00 = sxx * syy - sxy * sxy
    c01 = -(sx * syy - sxy * sy)
    c02 = sx * sxy - sxx * sy
    det = s0 * c00 + sx * c01 + sy * c02
    scale = s0 * jnp.maximum(c00, 1e-300)
    good = (det > 1e-3 * scale) & (s0 > 3.0)
    safe = jnp.where(good, det, 1.0)
    mls = (c00 * f0 + c01 * fx + c02 * fy) / safe
    shepard = f0 / s0
    lo = jnp.minimum(rho0, jnp.min(jnp.where(m, rj, jnp.inf), 1))
    hi = jnp.maximum(rho0, jnp.max(jnp.where(m, rj, -jnp.inf), 1))
    mixed = jnp.any(m & (rj != rho0[:, None]), axis=1)
    smooth = jnp.clip(jnp.where(good, mls, shepard), lo, hi)
    return jnp.where(mixed & fluid, smooth, rho0)


def wall_density(pairs: ops.Pairs, rho0, fluid, re: float, default):
    """Density of wall particles: Shepard average of their fluid neighbours' ρ0 (``default`` if none)."""
    m = ops.within(pairs, re, fluid)
    w = jnp.where(m, (1.0 - pairs.r / re) ** 2, 0.0)
    total = jnp.sum(w, 1)
    return jnp.where(total > 0, jnp.sum(w * rho0[pairs.j], 1) / jnp.where(total > 0, total, 1.0), default)


def ecs_band_reference(n, p_old, pairs: ops.Pairs, re: float, member, strain, n0: float, bounds, scale=1.0):
    """The band edge a gas particle's number density is compensated towards (n itself inside the band).

    ``strain(p)`` is each row's EOS strain ε(p) (``jcmps.eos.strain``: κ p for the linear EOS); with the HS
    normalisation s, a volumetric strain ε corresponds to n = n0 (1 + ε / s).
    """
    m = ops.within(pairs, re, member)
    p_min = jnp.minimum(p_old, jnp.min(jnp.where(m, p_old[pairs.j], jnp.inf), 1))
    p_max = jnp.maximum(p_old, jnp.max(jnp.where(m, p_old[pairs.j], -jnp.inf), 1))
    n_min = n0 * (1.0 + strain(p_min) / scale) * (1.0 - bounds[0])
    n_max = n0 * (1.0 + strain(p_max) / scale) * (1.0 + bounds[1])
    return jnp.where(n > n_max, n_max, jnp.where(n < n_min, n_min, n))


def neighbourhood_strain(pairs: ops.Pairs, re: float, strain):
    """ε̄_i = Σ_j w_ij ε_j / Σ_j w_ij over the neighbours within ``re`` (0 for a row without any): the EOS strain
    of a particle's kernel, by the share of each neighbour in its number density."""
    w = ops.pair_weights(pairs, re, None)
    return jnp.sum(w * strain[pairs.j], axis=1) / jnp.maximum(jnp.sum(w, axis=1), 1e-12)


def band_members(rule: str, member, gas):
    """Whose pressures set a gas particle's band edges (``scheme.gas_ecs_band``): every member neighbour
    (``"member"``), the gas neighbours (``"gas"``) or none (``"self"``: the particle's own pressure)."""
    if rule == "member":
        return member
    if rule == "gas":
        return gas
    return jnp.zeros_like(gas)


def gas_relaxation(n, n_ref, gas, n0: float, dt, gamma: float, scale=1.0):
    """γ_g s (n_i − n_ref,i)/(n0 Δt) at gas rows, 0 elsewhere (n_ref: the band edge, n0 where None)."""
    ref = n0 if n_ref is None else n_ref
    return jnp.where(gas, relaxation_term(n, ref, n0, dt, gamma, scale), 0.0)


def particle_area(n, n0: float, l0: float, scale=1.0):
    """Area of a particle, l0² / (1 + s (n/n0 − 1)) (s the HS normalisation: a volumetric strain is s Δn/n0)."""
    return l0 * l0 / jnp.maximum(1.0 + scale * (n / n0 - 1.0), 1e-6)


def phase_areas(area, phase, fluid, n_phases: int):
    """(n_phases,) area of each phase: the sum of its particles' areas."""
    a = jnp.where(fluid, area, 0.0)
    return jnp.stack([jnp.sum(jnp.where(phase == k, a, 0.0)) for k in range(n_phases)])


def shift(pairs: ops.Pairs, re: float, n0: float, l0: float, include, alpha: float, max_shift: float):
    """(2, N) Fickian shift δr_i = −α l0² (d/n0) Σ_j r_ij w_ij / r² (neighbours in ``include``), |δr| ≤ max_shift l0."""
    w = ops.pair_weights(pairs, re, include)
    gx = ops.DIM / n0 * jnp.sum(w * pairs.dx / pairs.r**2, axis=1)
    gy = ops.DIM / n0 * jnp.sum(w * pairs.dy / pairs.r**2, axis=1)
    d = -alpha * l0 * l0 * jnp.stack([gx, gy])
    size = jnp.sqrt(jnp.sum(d * d, axis=0))
    limit = max_shift * l0
    factor = jnp.where(size > limit, limit / jnp.where(size > 0, size, 1.0), 1.0)
    return d * factor


def wall_compressibility(pairs: ops.Pairs, re: float, n0: float, kappa0, fluid):
    """κ_w,i = (1/n0) Σ_{j fluid, r < re} w_ij κ0_j: the compressibility of the fluid in a row's kernel, weighted
    by its share of the lattice number density (half of κ_fluid at a flat wall, 0 at a dry wall)."""
    w = ops.pair_weights(pairs, re, fluid)
    return jnp.sum(w * kappa0[pairs.j], axis=1) / n0


def gas_volume(n, n0: float, gas, cap: float):
    """V_j (N,): a gas particle's area relative to the lattice, min(n0/n_j, cap); 1 for every other particle."""
    return jnp.where(gas, jnp.minimum(n0 / jnp.maximum(n, 1e-12), cap), 1.0)


def volume_weighted_surface_terms(pairs: ops.Pairs, re: float, n0: float, include, gas, n, cap: float):
    """(ñ, asymmetry) with gas neighbours weighted by V_j = min(n0/n_j, cap), other neighbours by 1:
    ñ_i = Σ_j V_j w_ij, a_i = |(1/n0) Σ_j V_j w_ij r_ij/r|."""
    vol = gas_volume(n, n0, gas, cap)
    w = ops.pair_weights(pairs, re, include) * vol[pairs.j]
    ax = jnp.sum(w * pairs.dx / pairs.r, axis=1) / n0
    ay = jnp.sum(w * pairs.dy / pairs.r, axis=1) / n0
    return jnp.sum(w, axis=1), jnp.sqrt(ax * ax + ay * ay)


def mixture_compressibility(pairs: ops.Pairs, kappa0, fluid, re: float):
    """κ̃ (N,): Shepard average Σ W κ_j / Σ W over i (W = 1) and its fluid neighbours, W = (1 − r/re)², at fluid
    particles with a neighbour of another compressibility; κ0 elsewhere (pure phases are unchanged)."""
    m = ops.within(pairs, re, fluid)
    w = jnp.where(m, (1.0 - pairs.r / re) ** 2, 0.0)
    kj = kappa0[pairs.j]
    mixed = jnp.any(m & (kj != kappa0[:, None]), axis=1)
    avg = (kappa0 + jnp.sum(w * kj, axis=1)) / (1.0 + jnp.sum(w, axis=1))
    return jnp.where(mixed & fluid, avg, kappa0)


def phase_source_terms(pairs: ops.Pairs, vel, vel_now, re: float, n0: float, include, gas, liquid, n,
                       cap: float = 2.0):
    """(Dn/Dt*, Dn/Dt^k, n) for the PPE source with liquid rows measuring their own phase (see the module notes).

    At ``liquid`` rows: (Dn/Dt)_i = −Σ_{j ∈ include, j ∉ gas} (re/r³)(r_ij · u_ij) for u = ``vel`` and
    ``vel_now`` (None: not computed), n_i = Σ_{j ∉ gas} w_ij + Σ_{j ∈ gas} w_ij min(n0/n_j, cap); at every other
    row the full sums over ``include`` (n_i = ``n``, the full number density at radius ``re``).
    """
    own = ops.within(pairs, re, include) & (~liquid[:, None] | ~gas[pairs.j])
    w = ops.pair_weights(pairs, re, include)
    vol = gas_volume(n, n0, gas, cap)
    n_vol = jnp.sum(w * vol[pairs.j], axis=1)
    n_out = jnp.where(liquid, n_vol, n)
    dndt_now = None if vel_now is None else ops.dndt_hs(pairs, vel_now, re, pair_mask=own)
    return ops.dndt_hs(pairs, vel, re, pair_mask=own), dndt_now, n_out
