"""The particle state: fixed-capacity arrays, particle kinds and the traced physical parameters.

Layout (N = capacity, fixed for a run so that every step has static shapes):

* ``pos``, ``vel``: (2, N) float64, x and y stored as separate contiguous rows.
* ``p``: (N,) pressure [Pa, gauge].
* ``kind``: (N,) int32, one of FLUID, WALL (carries pressure, a PPE row), DUMMY (fills the number density
  only), INACTIVE (padding or particles that left the domain; excluded from every sum).
* ``phase``: (N,) int32 index into the phase table (``Physics.rho`` etc.). Walls and dummies take phase 0.
* ``anchor``: (N,) int32, for a dummy particle the index of its nearest wall particle (its pressure is
  extrapolated from there); for every other particle its own index.
* ``body``: (N,) int32, the rigid body a wall/dummy particle belongs to (−1: the fixed tank, fluid, padding).
* ``normal``: (2, N) outward normal times length element n_i ΔS_i of a body's wall particles (0 elsewhere).
* ``body_pos``, ``body_vel``: (n_bodies, 2) displacement from the start and velocity of each rigid body.

``Physics`` holds the float parameters that a user may differentiate or sweep: per-phase ρ0, ν, Cs, gravity and Δt.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

FLUID = 0
WALL = 1
DUMMY = 2
INACTIVE = 3


class State(NamedTuple):
    """Everything that changes during a run (a pytree)."""

    pos: jax.Array  # (2, N)
    vel: jax.Array  # (2, N)
    p: jax.Array  # (N,)
    kind: jax.Array  # (N,) int32
    phase: jax.Array  # (N,) int32
    time: jax.Array  # ()
    step: jax.Array  # () int32
    n_left: jax.Array  # () int32, fluid particles deactivated because they left the domain
    anchor: jax.Array  # (N,) int32
    body: jax.Array | None = None  # (N,) int32, -1 = no body
    normal: jax.Array | None = None  # (2, N)
    body_pos: jax.Array | None = None  # (n_bodies, 2)
    body_vel: jax.Array | None = None  # (n_bodies, 2)

    @property
    def capacity(self) -> int:
        return self.p.shape[0]


class Physics(NamedTuple):
    """Traced physical parameters (differentiable, vmappable).

    Attributes:
        rho: (n_phases,) reference densities ρ0 [kg/m³].
        nu: (n_phases,) kinematic viscosities [m²/s].
        cs: (n_phases,) sound speeds [m/s]; inf for an incompressible phase.
        gravity: (2,) [m/s²].
        dt: () time step [s].
        ecs_bounds: (2,) relative widening (δ_min, δ_max) of the gas ECS band
            [n0(1 + ε(p_min))(1 − δ_min), n0(1 + ε(p_max))(1 + δ_max)]; (0, 0) is the EOS band itself.
        gamma: (n_phases,) adiabatic exponents γ (0: the phase's EOS is linear; ``jcmps.eos``), or None when no
            phase is adiabatic.
        p_atm: () ambient pressure of the adiabatic EOS [Pa], or None.
    """

    rho: jax.Array
    nu: jax.Array
    cs: jax.Array
    gravity: jax.Array
    dt: jax.Array
    ecs_bounds: jax.Array
    gamma: jax.Array | None = None
    p_atm: jax.Array | None = None


def nearest_wall(pos: np.ndarray, kind: np.ndarray, body: np.ndarray | None = None, block: int = 2048) -> np.ndarray:
    """anchor[i] = index of the WALL particle nearest to DUMMY particle i, of the same rigid body (or of the tank,
    body −1); i itself for other particles."""
    anchor = np.arange(len(kind), dtype=np.int32)
    body = np.full(len(kind), -1) if body is None else np.asarray(body)
    for b in np.unique(body[kind == DUMMY]):
        walls = np.nonzero((kind == WALL) & (body == b))[0]
        dummies = np.nonzero((kind == DUMMY) & (body == b))[0]
        if len(walls) == 0:
            continue
        wp = pos[:, walls]
        for s in range(0, len(dummies), block):
            d = dummies[s : s + block]
            d2 = (pos[0, d, None] - wp[0, None, :]) ** 2 + (pos[1, d, None] - wp[1, None, :]) ** 2
            anchor[d] = walls[np.argmin(d2, axis=1)]
    return anchor


def make_state(pos: np.ndarray, kind: np.ndarray, phase: np.ndarray | None = None, vel: np.ndarray | None = None,
               capacity: int | None = None, body: np.ndarray | None = None, normal: np.ndarray | None = None,
               body_vel: np.ndarray | None = None) -> State:
    """Build a ``State`` from NumPy arrays, padding to ``capacity`` with INACTIVE particles.

    Args:
        pos: (2, M) positions.
        kind: (M,) kinds.
        phase: (M,) phase indices (default 0).
        vel: (2, M) velocities (default 0).
        capacity: total slots N ≥ M (default M).
        body: (M,) rigid-body index of each particle (default −1: none).
        normal: (2, M) n ΔS of body wall particles (default 0).
        body_vel: (n_bodies, 2) initial body velocities (default: none).
    """
    pos = np.asarray(pos, dtype=np.float64)
    m = pos.shape[1]
    capacity = m if capacity is None else int(capacity)
    if capacity < m:
        raise ValueError(f"capacity {capacity} is smaller than the {m} particles of the scene")
    pad = capacity - m
    kind = np.asarray(kind, dtype=np.int32)
    phase = np.zeros(m, np.int32) if phase is None else np.asarray(phase, dtype=np.int32)
    vel = np.zeros((2, m)) if vel is None else np.asarray(vel, dtype=np.float64)
    body = np.full(m, -1, np.int32) if body is None else np.asarray(body, dtype=np.int32)
    normal = np.zeros((2, m)) if normal is None else np.asarray(normal, dtype=np.float64)
    body_vel = np.zeros((0, 2)) if body_vel is None else np.asarray(body_vel, dtype=np.float64).reshape(-1, 2)
    far = pos.min(axis=1, keepdims=True) if m else np.zeros((2, 1))
    return State(
        pos=jnp.asarray(np.concatenate([pos, np.repeat(far, pad, axis=1)], axis=1)),
        vel=jnp.asarray(np.concatenate([vel, np.zeros((2, pad))], axis=1)),
        p=jnp.zeros(capacity),
        kind=jnp.asarray(np.concatenate([kind, np.full(pad, INACTIVE, np.int32)])),
        phase=jnp.asarray(np.concatenate([phase, np.zeros(pad, np.int32)])),
        time=jnp.asarray(0.0),
        step=jnp.asarray(0, jnp.int32),
        n_left=jnp.asarray(0, jnp.int32),
        anchor=jnp.asarray(np.concatenate([nearest_wall(pos, kind, body), np.arange(m, capacity, dtype=np.int32)])),
        body=jnp.asarray(np.concatenate([body, np.full(pad, -1, np.int32)])),
        normal=jnp.asarray(np.concatenate([normal, np.zeros((2, pad))], axis=1)),
        body_pos=jnp.zeros_like(jnp.asarray(body_vel)),
        body_vel=jnp.asarray(body_vel),
    )
