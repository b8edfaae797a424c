"""The static description of a run (``Model``: a jit static argument) and what one step reports (``StepRecord``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import jax

from . import neighbors
from .bodies import BodyMotion
from .config import Scheme, SolverOptions, TimeStepping
from .kernels import hl_lattice_scale, hs_lattice_scale, lattice_constants
from .probes import Probe, RegionProbe


@dataclass(frozen=True)
class Model:
    """Everything static about a run: scheme, solver, grid, l0, probes and the integrator's time-stepping options
    (hashable: a jit static argument)."""

    scheme: Scheme
    solver: SolverOptions
    grid: neighbors.CellGrid
    l0: float
    probes: tuple[Probe, ...] = ()
    regions: tuple[RegionProbe, ...] = ()
    n_phases: int = 1
    gas_phases: tuple[int, ...] = ()
    bodies: tuple[BodyMotion, ...] = ()
    stepping: TimeStepping = TimeStepping()
    adiabatic: bool = False  # a phase follows the adiabatic EOS (``jcmps.eos``; Physics.gamma, Physics.p_atm)
    # the rows the blocked pair passes evaluate (``operators.map_rows``), as ranges [start, stop) of particle
    # indices: every particle but the dummies, which no PPE row, gradient, collision or shift reads (a third of the
    # rows of a small tank: docs/benchmarks.md, "Small steps"); empty: every row
    pair_rows: tuple[tuple[int, int], ...] = ()
    # Derived lattice constants (filled in __post_init__).
    n0_n: float = field(init=False)
    n0_ppe: float = field(init=False)
    lam_ppe: float = field(init=False)
    hl_scale: float = field(init=False)
    hs_scale: float = field(init=False)
    count_n: int = field(init=False)  # lattice neighbour count N0 within re_n

    def __post_init__(self):
        cn = lattice_constants(self.scheme.re_n)
        cp = lattice_constants(self.scheme.re_ppe)
        object.__setattr__(self, "n0_n", cn.n0)
        object.__setattr__(self, "count_n", cn.count)
        object.__setattr__(self, "n0_ppe", cp.n0)
        object.__setattr__(self, "lam_ppe", cp.lam)
        object.__setattr__(self, "hl_scale", hl_lattice_scale(self.scheme.re_ppe))
        hs = hs_lattice_scale(self.scheme.re_ppe) if self.scheme.hs_normalisation == "lattice" else 1.0
        object.__setattr__(self, "hs_scale", hs)

    @property
    def re_n(self) -> float:
        return self.scheme.re_n * self.l0

    @property
    def re_ppe(self) -> float:
        return self.scheme.re_ppe * self.l0

    @property
    def re_max(self) -> float:
        return max(self.re_n, self.re_ppe)

    def with_grid(self, grid: neighbors.CellGrid) -> Model:
        """This model with other neighbour capacities."""
        return dataclasses.replace(self, grid=grid)


class StepRecord(NamedTuple):
    """What one step reports (stacked over a chunk by ``lax.scan``)."""

    time: jax.Array
    probes: jax.Array  # (n_probes,)
    regions: jax.Array  # (n_regions, 4): mean pressure, area, particle count, volume-weighted mean pressure
    phase_area: jax.Array  # (n_phases,)
    phase_count: jax.Array  # (n_phases,) active fluid particles of each phase
    front: jax.Array
    cg_iters: jax.Array
    residual: jax.Array
    initial_residual: jax.Array
    converged: jax.Array
    n_fluid: jax.Array
    mean_n_ratio: jax.Array  # mean n_i / n0 over interior liquid particles
    max_speed: jax.Array
    momentum_x: jax.Array  # Σ m u over fluid particles, m = ρ0 l0² per unit span [kg m/s per m]
    momentum_y: jax.Array
    kinetic_energy: jax.Array  # ½ Σ m |u|² [J per m]
    potential_energy: jax.Array  # −Σ m g·r [J per m]
    fastest: jax.Array  # index of the fastest fluid particle
    finite: jax.Array
    cell_overflow: jax.Array
    list_overflow: jax.Array
    max_cell_count: jax.Array
    max_neighbors: jax.Array
    body_force: jax.Array  # (n_bodies, 2) fluid force per unit span F = −Σ p n ΔS [N/m]
    body_pos: jax.Array  # (n_bodies, 2) displacement from the start [m]
    body_vel: jax.Array  # (n_bodies, 2) [m/s]
    body_peak: jax.Array  # (n_bodies,) largest pressure on the body's wall particles [Pa]
    # extremes and blow-up diagnostics: the largest pressure of a fluid or wall particle; the n_i/n0 range of
    # fluid particles (max over all, min over those off the free surface with neighbours) and the particles holding
    # it; the particles with a non-finite pressure, position or velocity (count, first index or -1, bits 1/2/4 =
    # which of p/position/velocity are non-finite anywhere)
    p_max: jax.Array
    n_ratio_max: jax.Array
    n_ratio_min: jax.Array
    n_max_particle: jax.Array
    n_min_particle: jax.Array
    nonfinite_count: jax.Array
    nonfinite_particle: jax.Array
    nonfinite_quantity: jax.Array
    dt_ratio: jax.Array  # Δt of this step / the run's Δt (1 unless run.adaptive_dt)
