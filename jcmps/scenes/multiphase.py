"""Liquid–gas scenes: the liquid piston on a gas layer and the two-layer tank.

Phase 0 is the liquid, phase 1 the gas. Both scenes compile the multiphase terms (``scheme.multiphase = true``) and
keep negative gauge pressures (a gas expands below the ambient pressure).

* ``piston``: a closed-bottom channel of width W holds a gas layer of thickness e0 under a liquid column of height
  h with a free surface on top. The liquid starts with a downward speed v0 (gravity off by default: no
  Rayleigh–Taylor instability of the heavy-over-light interface). Small oscillations have
  ω² = ρ_g Cs_g² / (ρ_l h e0) (linear EOS); at first contact a struck gas column carries the acoustic jump ρ_g Cs_g v0.
* ``two_layer``: a closed tank with liquid of depth h under gas filling the rest: no free surface at all, so no
  Dirichlet row; the gas compressibility keeps the system definite. Its scheme (``TWO_LAYER``) adds the split
  standard gradient, a Fickian shift of the gas and the closed-domain compatibility of the PPE source.
* ``liquid_impact``: a liquid body with a circular lower front (radius of curvature R) moving down at speed V
  through gas onto the flat bottom of an open tank (the Braeunig et al. 2009 type of impact); ``gas = false``
  runs the same body in void. A compressible liquid (finite ``cs_liquid``, resolved by the time step) bounds the
  no-gas impact pressure by the acoustic value ρ_l c_l V; the gas trapped under the front cushions it. Its scheme
  (``LIQUID_IMPACT``) adds the phase-consistent source at liquid rows, the escaping-gas switches, and gas rows that
  keep the gas's own κ and are pulled back to their EOS (so that the trapped pocket follows its EOS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, Phase, RunOptions
from ..particles import FLUID
from ..probes import Probe, RegionProbe
from ..scheme.presets import DAM_BREAK_AIR, LIQUID_IMPACT, MULTIPHASE, TWO_LAYER
from . import geometry
from .base import SceneSetup, SceneSpec, param, positive, register
from .tanks import far_wall_probes

def ecs_bounds_of(p) -> tuple[float, float]:
    """(δ_min, δ_max): n_min = n0(1 + κ p_min)(1 − δ_min) ≤ n_max = n0(1 + κ p_max)(1 + δ_max) needs both ≥ 0."""
    if not (0.0 <= p.ecs_band_min < 1.0):
        raise ConfigError(f"params.ecs_band_min must be in [0, 1) (else n_min > n_max), got {p.ecs_band_min!r}")
    if not (p.ecs_band_max >= 0.0):
        raise ConfigError(f"params.ecs_band_max must be >= 0 (else n_min > n_max), got {p.ecs_band_max!r}")
    return (p.ecs_band_min, p.ecs_band_max)


def gas_sound_speed(p) -> float:
    """The gas's sound speed at rest: ``cs_gas`` (linear EOS) or √(γ p_atm/ρ_gas) (``gamma_gas`` > 0)."""
    if p.gamma_gas > 0:
        if not p.p_atm > 0:
            raise ConfigError(f"params.p_atm must be a positive ambient pressure [Pa], got {p.p_atm!r}")
        return Phase.adiabatic_sound_speed(p.rho_gas, p.gamma_gas, p.p_atm)
    return p.cs_gas


def gas_bulk_modulus(p) -> float:
    """ρ_g c_g² at rest (γ p_atm for the adiabatic gas)."""
    return p.rho_gas * gas_sound_speed(p) ** 2


def gas_eos(p) -> tuple[float, float]:
    """(γ, stiffness) of the scene's gas for ``jcmps.eos``: (γ, p_atm) adiabatic, (0, ρ_g c_g²) linear."""
    return (p.gamma_gas, p.p_atm) if p.gamma_gas > 0 else (0.0, gas_bulk_modulus(p))


def liquid_gas_phases(p) -> tuple[Phase, ...]:
    liquid = Phase("liquid", p.rho_liquid, p.nu_liquid, p.cs_liquid)
    gas = Phase("gas", p.rho_gas, p.nu_gas, gas_sound_speed(p), gas=True, gamma=p.gamma_gas)
    liquid.validate("params", "_liquid")
    gas.validate("params", "_gas")
    return liquid, gas


def fluid_layer(x0, y0, width, height, l0, phase):
    pos, kind = geometry.fluid_block(x0, y0, width, height, l0)
    return pos, kind, np.full(pos.shape[1], phase, np.int32)


def assemble_layers(walls, layers):
    """(pos, kind, phase) of tank walls (phase 0) followed by fluid layers from ``fluid_layer``."""
    walls_pos, walls_kind = walls
    pos = np.concatenate([walls_pos] + [q[0] for q in layers], axis=1)
    kind = np.concatenate([walls_kind] + [q[1] for q in layers])
    phase = np.concatenate([np.zeros(len(walls_kind), np.int32)] + [q[2] for q in layers])
    return pos, kind, phase


@dataclass(frozen=True)
class LiquidGasParams:
    """Phase properties and gas ECS band shared by the liquid–gas scenes."""

    rho_liquid: float = param(1000.0, "liquid density [kg/m^3]")
    nu_liquid: float = param(1.0e-6, "liquid kinematic viscosity [m^2/s]")
    cs_liquid: float = param(1500.0, "liquid sound speed [m/s] (inf: incompressible)", infinite_ok=True)
    rho_gas: float = param(1.2, "gas density [kg/m^3]")
    nu_gas: float = param(1.5e-5, "gas kinematic viscosity [m^2/s]")
    cs_gas: float = param(340.0, "gas sound speed [m/s] of the linear EOS p = c^2 (rho - rho0)")
    gamma_gas: float = param(0.0, "adiabatic exponent of the gas: 0 for the linear EOS, else p + p_atm = "
                                  "p_atm (rho/rho0)^gamma with c = sqrt(gamma p_atm / rho_gas) (cs_gas unused)")
    p_atm: float = param(101325.0, "ambient pressure of the adiabatic gas [Pa]")
    ecs_band_min: float = param(0.0, "gas ECS band widening below n0 (1 + kappa p_min) [-]")
    ecs_band_max: float = param(0.0, "gas ECS band widening above n0 (1 + kappa p_max) [-]")


@dataclass(frozen=True)
class PistonParams(LiquidGasParams):
    l0: float = param(0.0025, "particle spacing [m]")
    width: float = param(0.05, "channel width W [m]")
    gas_thickness: float = param(0.05, "gas layer thickness e0 [m]")
    liquid_height: float = param(0.1, "liquid column height h [m]")
    v0: float = param(0.05, "initial downward speed of the liquid [m/s]")
    gravity: float = param(0.0, "gravitational acceleration [m/s^2]")
    steps_per_period: float = param(200.0, "time steps per oscillation period (sets dt_max)")


def piston_omega(p: PistonParams) -> float:
    """ω = √(ρ_g Cs_g² / (ρ_l h e0)) (linear EOS) = √(γ p_atm / (ρ_l h e0)) (adiabatic, ρ_g c² = γ p_atm)."""
    return math.sqrt(gas_bulk_modulus(p) / (p.rho_liquid * p.liquid_height * p.gas_thickness))


def build_piston(p: PistonParams) -> SceneSetup:
    positive("l0", p.l0)
    positive("gas_thickness", p.gas_thickness)
    positive("liquid_height", p.liquid_height)
    positive("steps_per_period", p.steps_per_period)
    p = geometry.on_lattice(p, ("width", "gas_thickness", "liquid_height"))
    phases = liquid_gas_phases(p)
    height = p.gas_thickness + p.liquid_height
    tank_height = height + 0.5 * p.liquid_height
    gas = fluid_layer(0.0, 0.0, p.width, p.gas_thickness, p.l0, 1)
    liquid = fluid_layer(0.0, p.gas_thickness, p.width, p.liquid_height, p.l0, 0)
    pos, kind, phase = assemble_layers(geometry.tank(p.width, geometry.snap(tank_height, p.l0), p.l0), (gas, liquid))
    vel = np.zeros_like(pos)
    vel[1, (kind == FLUID) & (phase == 0)] = -p.v0
    omega = piston_omega(p)
    period = 2 * math.pi / omega
    probes = (Probe("gas_mid", p.width / 2, p.gas_thickness / 2, 2 * p.l0),
              Probe("bottom", p.width / 2, 0.0, 2 * p.l0))
    regions = (RegionProbe("gas", -p.l0, -p.l0, p.width + p.l0, tank_height, 1),)
    lower, upper = geometry.domain(p.width, tank_height, p.l0, headroom=0.5 * p.liquid_height)
    return SceneSetup(
        pos=pos, kind=kind, phase=phase, vel=vel, l0=p.l0, phases=phases, probes=probes, regions=regions,
        lower=lower, upper=upper,
        u_ref=max(abs(p.v0), 1e-3), gravity=(0.0, -p.gravity), dt_max=period / p.steps_per_period,
        ecs_bounds=ecs_bounds_of(p),
        scales={"omega": omega, "period": period, "jump": p.rho_gas * gas_sound_speed(p) * p.v0},
    )


@dataclass(frozen=True)
class TwoLayerParams(LiquidGasParams):
    l0: float = param(0.01, "particle spacing [m]")
    width: float = param(0.2, "tank width [m]")
    tank_height: float = param(0.4, "closed tank height [m]")
    liquid_depth: float = param(0.2, "liquid depth h [m]")
    gravity: float = param(9.81, "gravitational acceleration [m/s^2]")


def build_two_layer(p: TwoLayerParams) -> SceneSetup:
    positive("l0", p.l0)
    positive("liquid_depth", p.liquid_depth)
    p = geometry.on_lattice(p, ("width", "tank_height", "liquid_depth"))
    if p.liquid_depth >= p.tank_height:
        raise ConfigError(f"params.liquid_depth = {p.liquid_depth} must be below tank_height = {p.tank_height}")
    phases = liquid_gas_phases(p)
    liquid = fluid_layer(0.0, 0.0, p.width, p.liquid_depth, p.l0, 0)
    gas = fluid_layer(0.0, p.liquid_depth, p.width, p.tank_height - p.liquid_depth, p.l0, 1)
    pos, kind, phase = assemble_layers(geometry.tank(p.width, p.tank_height, p.l0, closed_top=True), (liquid, gas))
    probes = (Probe("bottom", p.width / 2, 0.0, 2 * p.l0),
              Probe("interface", p.width / 2, p.liquid_depth, 2 * p.l0),
              Probe("top", p.width / 2, p.tank_height, 2 * p.l0))
    regions = (RegionProbe("gas", -p.l0, -p.l0, p.width + p.l0, p.tank_height + p.l0, 1),)
    lower, upper = geometry.domain(p.width, p.tank_height, p.l0)
    return SceneSetup(
        pos=pos, kind=kind, phase=phase, l0=p.l0, phases=phases, probes=probes, regions=regions,
        lower=lower, upper=upper,
        u_ref=math.sqrt(2 * max(p.gravity, 1.0) * p.liquid_depth), gravity=(0.0, -p.gravity),
        scales={"H": p.liquid_depth}, ecs_bounds=ecs_bounds_of(p),
    )


@dataclass(frozen=True)
class DamBreakAirParams(LiquidGasParams):
    l0: float = param(0.01, "particle spacing [m]")
    column_width: float = param(0.6, "water column width L [m]")
    column_height: float = param(0.3, "water column height H [m]")
    tank_width: float = param(1.61, "tank width [m] (sensors on the far wall)")
    tank_height: float = param(0.6, "tank wall height [m]; air fills the tank to this height")
    sensor_heights: tuple[float, ...] = param((0.003, 0.015, 0.03, 0.08), "far-wall sensor heights [m]")
    probe_radius: float = param(2.0, "probe averaging radius [l0]")
    gravity: float = param(9.81, "gravitational acceleration [m/s^2]")


def build_dam_break_air(p: DamBreakAirParams) -> SceneSetup:
    """The Lobovsky dam break with the rest of the tank filled with air (open top: atmosphere above)."""
    for name in ("l0", "column_width", "column_height", "tank_width", "tank_height", "probe_radius"):
        positive(name, getattr(p, name))
    p = geometry.on_lattice(p, ("column_width", "column_height", "tank_width", "tank_height"))
    if p.column_width >= p.tank_width or p.column_height >= p.tank_height:
        raise ConfigError("params.column_width/column_height: the water column must fit inside the tank with air"
                          " above and beside it")
    phases = liquid_gas_phases(p)
    water = fluid_layer(0.0, 0.0, p.column_width, p.column_height, p.l0, 0)
    air_side = fluid_layer(p.column_width, 0.0, p.tank_width - p.column_width, p.column_height, p.l0, 1)
    air_top = fluid_layer(0.0, p.column_height, p.tank_width, p.tank_height - p.column_height, p.l0, 1)
    pos, kind, phase = assemble_layers(geometry.tank(p.tank_width, p.tank_height, p.l0), (water, air_side, air_top))
    probes = far_wall_probes(p.tank_width, p.sensor_heights, p.probe_radius * p.l0)
    lower, upper = geometry.domain(p.tank_width, p.tank_height, p.l0, headroom=0.5 * p.tank_height)
    return SceneSetup(
        pos=pos, kind=kind, phase=phase, l0=p.l0, phases=phases, probes=probes, lower=lower, upper=upper,
        u_ref=math.sqrt(2 * p.gravity * p.column_height), gravity=(0.0, -p.gravity),
        scales={"H": p.column_height, "L": p.column_width}, ecs_bounds=ecs_bounds_of(p),
    )


@dataclass(frozen=True)
class LiquidImpactParams(LiquidGasParams):
    cs_liquid: float = param(100.0, "liquid (artificial) sound speed c_l [m/s]; the time step resolves it")
    l0: float = param(0.004, "particle spacing [m]")
    tank_width: float = param(0.4, "tank width [m]")
    body_width: float = param(0.2, "liquid body width [m]")
    body_height: float = param(0.1, "liquid body height above its lowest point [m]")
    front_radius: float = param(0.4, "radius of curvature R of the lower front [m] (large: flat front)")
    gap: float = param(0.04, "initial height of the lowest point of the front above the wall [m] (the gas film needs"
                              " many l0)")
    speed: float = param(5.0, "initial downward speed V of the body [m/s]")
    gas: bool = param(True, "fill the tank around the body with gas (false: the body falls in void)")
    gas_above: float = param(0.05, "gas (or void) layer above the body's top [m]; a thin one is sucked into its wake")
    acoustic_courant: float = param(0.5, "c_l dt / l0: time steps per liquid acoustic crossing of l0")
    sensor_offsets: tuple[float, ...] = param((0.0, 0.025, 0.05), "wall sensors at these distances from the centre [m]")
    gravity: float = param(0.0, "gravitational acceleration [m/s^2]")


def body_front_height(x, p: LiquidImpactParams):
    """Height of the circular lower front above the wall at distance x from the centre: gap + R − √(R² − x²)."""
    return p.gap + p.front_radius - np.sqrt(np.maximum(p.front_radius**2 - x**2, 0.0))


def build_liquid_impact(p: LiquidImpactParams) -> SceneSetup:
    for name in ("l0", "body_width", "body_height", "front_radius", "gap", "speed", "acoustic_courant", "gas_above"):
        positive(name, getattr(p, name))
    p = geometry.on_lattice(p, ("tank_width",))
    if p.front_radius < p.body_width / 2:
        raise ConfigError(f"params.front_radius = {p.front_radius} must be at least body_width / 2 = "
                          f"{p.body_width / 2}")
    if p.body_width >= p.tank_width:
        raise ConfigError(f"params.body_width = {p.body_width} must be below tank_width = {p.tank_width}")
    liquid, gas = liquid_gas_phases(p)
    centre = p.tank_width / 2
    height = geometry.snap(p.gap + p.body_height + p.gas_above, p.l0)
    lattice = geometry.block(0.0, 0.0, geometry.cells_along(p.tank_width, p.l0, "tank width"),
                             geometry.cells_along(height, p.l0, "tank height"), p.l0)
    dx = lattice[0] - centre
    inside = (np.abs(dx) <= p.body_width / 2) & (lattice[1] >= body_front_height(dx, p)) & (
        lattice[1] <= p.gap + p.body_height)
    layers = [(lattice[:, inside], np.full(inside.sum(), FLUID, np.int32), np.zeros(inside.sum(), np.int32))]
    if p.gas:
        layers.append((lattice[:, ~inside], np.full((~inside).sum(), FLUID, np.int32),
                       np.ones((~inside).sum(), np.int32)))
    pos, kind, phase = assemble_layers(geometry.tank(p.tank_width, height, p.l0), layers)
    vel = np.zeros_like(pos)
    vel[1, (kind == FLUID) & (phase == 0)] = -p.speed
    radius = 2 * p.l0
    probes = tuple(Probe(f"wall_{k}", centre + d, 0.0, radius) for k, d in enumerate(p.sensor_offsets))
    half = min(p.body_width / 4, math.sqrt(max(p.front_radius * p.gap, 0.0)) + 2 * p.l0)
    regions = (RegionProbe("pocket", centre - half, -p.l0, centre + half, p.gap, 1),) if p.gas else ()
    lower, upper = geometry.domain(p.tank_width, height, p.l0, headroom=0.5 * p.tank_width)
    dt = p.acoustic_courant * p.l0 / p.cs_liquid
    return SceneSetup(
        pos=pos, kind=kind, phase=phase, vel=vel, l0=p.l0, phases=(liquid, gas) if p.gas else (liquid,),
        probes=probes, regions=regions, lower=lower, upper=upper, u_ref=p.speed, gravity=(0.0, -p.gravity),
        dt_max=dt, ecs_bounds=ecs_bounds_of(p),
        scales={"acoustic": p.rho_liquid * p.cs_liquid * p.speed, "impact_time": p.gap / p.speed,
                "gas_bulk": gas_bulk_modulus(p)},
    )


register(
    SceneSpec(
        "piston", PistonParams, build_piston, RunOptions(t_end=0.15, output_interval=0.01, chunk_steps=200),
        "liquid column on a gas layer in a closed channel; omega^2 = rho_g Cs^2 / (rho_l h e0)", MULTIPHASE,
    )
)
register(
    SceneSpec(
        "two_layer", TwoLayerParams, build_two_layer, RunOptions(t_end=1.0, courant=0.1, output_interval=0.05),
        "gas over liquid in a closed tank (no free surface)", TWO_LAYER,
    )
)
register(
    SceneSpec(
        "dam_break_air", DamBreakAirParams, build_dam_break_air,
        RunOptions(t_end=1.0, courant=0.05, output_interval=0.05, adaptive_dt=0.2, step_retries=3),
        "Lobovsky dam break in an air-filled tank (two phases, open top)", DAM_BREAK_AIR,
    )
)
register(
    SceneSpec(
        "liquid_impact", LiquidImpactParams, build_liquid_impact,
        RunOptions(t_end=0.012, courant=0.5, output_interval=0.001, chunk_steps=50, adaptive_dt=0.2, step_retries=3),
        "liquid body with a curved front hitting a wall through gas (gas=false: in void); peak vs rho_l c_l V",
        LIQUID_IMPACT,
        # gas that follows its EOS sits at n0 (1 + p / (s ρ_g c_g²)) (s = 0.81, ρ_g c_g² = 139 kPa): 3 n0 at
        # 225 kPa, under the acoustic pressure ρ_l c_l V = 500 kPa, so a guard at 3 n0 stops on compressed gas
        # (the three c_l draws at l0 = 4 mm reach 2.81, 3.14 and 2.96 n0 and complete); a collapse jumps past
        # 7 n0 in one step (measured with the guard off)
        solver={"max_n_ratio": 5.0},
    )
)
