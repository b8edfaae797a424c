"""The gas's equation of state in the integrated PPE, and what follows from it: κ, the ECS band, bounds.

The PPE source integrates the volumetric strain ε = ρ/ρ0 − 1 = s (n − n0)/n0 (``jcmps.ppe.source_hs``), and its
diagonal term κ (p^{k+1} − p^k)/Δt² turns that strain into pressure with κ = dε/dp. Two equations of state:

* **linear** (the paper's, ``Phase.gamma = 0``): p = ρ0 c² ε, so κ = 1/(ρ0 c²), constant;
* **adiabatic** (``Phase.gamma = γ > 0``): p_abs = p + p_atm = p_atm (ρ/ρ0)^γ, so
  ε(p) = (1 + p/p_atm)^{1/γ} − 1 and κ(p) = dε/dp = (1 + ε)/(γ p_abs), evaluated at p^k (semi-implicit); at rest
  κ = 1/(γ p_atm), the linear κ when c² = γ p_atm/ρ0. A cushion of tens of kPa is a sizeable fraction of p_atm,
  where the two differ: the adiabat stiffens as it is squeezed and never lets a layer close.

γ and p_atm are traced (``Physics.gamma``, ``Physics.p_atm``), so gradients flow to γ.

**No-escape bounds.** A column of mass M per unit area striking a gas layer of thickness e0 at speed V stops when
its kinetic energy ½ M V² is stored in the gas, ∫ p de over the layer, uniformly compressed to e = e0/x:

* linear: E(x) = ρ0 c² e0 (ln x − 1 + 1/x), p_max = ρ0 c² (x − 1);
* adiabatic: E(x) = p_atm e0 ((x^{γ−1} − 1)/(γ − 1) − 1 + 1/x), p_max = p_atm (x^γ − 1).

``no_escape_bound`` solves E(x) = ½ M V² for x and returns (e_min, p_max).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

P_ATM = 101325.0  # standard atmosphere [Pa]
P_ABS_FLOOR = 1e-3  # p_abs is kept above this fraction of p_atm in κ(p) (a gas under tension cannot go below vacuum)


def adiabatic_strain(p, gamma, p_atm):
    """ε(p) = (1 + p/p_atm)^{1/γ} − 1, the volumetric strain ρ/ρ0 − 1 of the adiabat at gauge pressure p."""
    ratio = jnp.maximum(1.0 + p / p_atm, P_ABS_FLOOR)
    return ratio ** (1.0 / gamma) - 1.0


def adiabatic_compressibility(p, gamma, p_atm):
    """κ(p) = dε/dp = (1 + ε(p))/(γ p_abs) of the adiabat at gauge pressure p (p_abs floored, ``P_ABS_FLOOR``)."""
    ratio = jnp.maximum(1.0 + p / p_atm, P_ABS_FLOOR)
    return ratio ** (1.0 / gamma) / (gamma * p_atm * ratio)


def _per_row(adiabatic_form, linear, p, phase, phys, adiabatic: bool):
    """``adiabatic_form(p, γ, p_atm)`` on the rows of adiabatic phases (``phys.gamma[phase] > 0``), ``linear``
    elsewhere; ``adiabatic`` (static) = False traces the linear value only."""
    if not adiabatic:
        return linear
    gamma = phys.gamma[phase]
    safe = jnp.where(gamma > 0, gamma, 1.0)  # a finite exponent on the linear rows, whose value is discarded
    return jnp.where(gamma > 0, adiabatic_form(p, safe, phys.p_atm), linear)


def compressibility(kappa_linear, p, phase, phys, adiabatic: bool):
    """κ_i of every particle: 1/(ρ0 c²) (``kappa_linear``) on linear phases, κ(p_i^k) on adiabatic ones."""
    return _per_row(adiabatic_compressibility, kappa_linear, p, phase, phys, adiabatic)


def strain(p, kappa_linear, phase, phys, adiabatic: bool):
    """ε_i(p) of every particle at the gauge pressure p (array or per-row values): κ0 p on linear phases,
    ``adiabatic_strain`` on adiabatic ones."""
    return _per_row(adiabatic_strain, kappa_linear * p, p, phase, phys, adiabatic)


def layer_energy(x: float, e0: float, gamma: float, stiffness: float) -> float:
    """E(x) per unit area stored in a layer of thickness e0 compressed to e0/x: ``stiffness`` = ρ0 c² (γ = 0,
    linear) or p_atm (γ > 0, adiabatic; γ = 1 is the isotherm)."""
    if gamma <= 0 or gamma == 1.0:  # the linear EOS and the isotherm store the same energy
        return stiffness * e0 * (math.log(x) - 1.0 + 1.0 / x)
    return stiffness * e0 * ((x ** (gamma - 1.0) - 1.0) / (gamma - 1.0) - 1.0 + 1.0 / x)


def layer_pressure(x: float, gamma: float, stiffness: float) -> float:
    """Gauge pressure of the layer compressed to e0/x: ρ0 c² (x − 1) (linear) or p_atm (x^γ − 1) (adiabatic)."""
    return stiffness * (x - 1.0) if gamma <= 0 else stiffness * (x**gamma - 1.0)


def no_escape_bound(mass_per_area: float, speed: float, e0: float, gamma: float, stiffness: float
                    ) -> tuple[float, float]:
    """(e_min, p_max) of a column of ``mass_per_area`` [kg/m²] striking at ``speed`` a gas layer of thickness
    ``e0`` that cannot escape: E(x) = ½ M V² solved for x by bisection on log x (E grows monotonically)."""
    target = 0.5 * mass_per_area * speed**2
    if target <= 0:
        return e0, 0.0
    lo, hi = 0.0, 1.0
    while layer_energy(math.exp(hi), e0, gamma, stiffness) < target:
        hi *= 2.0
        if hi > 700:
            raise ValueError("no finite bound: the layer closes")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if layer_energy(math.exp(mid), e0, gamma, stiffness) < target:
            lo = mid
        else:
            hi = mid
    x = math.exp(0.5 * (lo + hi))
    return e0 / x, layer_pressure(x, gamma, stiffness)
