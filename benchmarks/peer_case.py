"""The compiled MPS peer's own dam break (MPS-Basic, ``../shared/peers``) as jcmps overrides, for the benchmarks
that run it beside the peer: a water column 0.25 m wide and 0.5 m high at the left wall of a tank 1.0 m wide, the
peer's fixed time step Δt = 4e-4 s at l0 = 0.01 m (∝ l0: 2e-4 at 0.005, 1e-4 at 0.0025), one far-wall pressure
sensor 0.02 m above the floor. ``wall_height`` is the tank wall's (0.6 m; the peer's figures also quote 1.4 m)."""

from __future__ import annotations

PEER_DT_AT_1CM = 4e-4  # s, MPS-Basic's Δt at l0 = 0.01 m
SENSOR_FACE = 0.005  # m, the far-wall sensor's face


def peer_dt(l0: float) -> float:
    """The peer's Δt at spacing ``l0`` [s]."""
    return PEER_DT_AT_1CM * l0 / 0.01


def peer_overrides(l0: float, t_end: float = 1.0, wall_height: float = 0.6) -> list[str]:
    """``--set`` overrides of the ``dam_break`` scene that make it the peer's dam break at ``l0``."""
    return [f"l0={l0}", "column_width=0.25", "column_height=0.5", "tank_width=1.0", f"tank_height={wall_height}",
            "sensor_heights=[0.02]", f"sensor_face={SENSOR_FACE}", f"run.dt={peer_dt(l0)}", f"run.t_end={t_end}",
            "run.progress=false"]
