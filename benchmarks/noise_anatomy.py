"""Where the Lobovsky wall-pressure noise lives (docs/findings.md, "Wall-pressure noise"), at l0 = 1 cm, 5 mm faces,
extrapolated surface pressure and the threshold free-surface rules (``scheme.surface_blend=false``, the scheme the
findings were measured with; ``scheme.surface_blend=true`` after the sub-command reads the default scheme); extra
``key=value`` overrides after the sub-command. Prints JSON lines.

* ``sensors``: seven wall sensors in one run (the four far-wall ones, floor at x = 0.9, 1.2, 1.45 m): each one's
  noise (std of p minus its 50 ms centred mean over t ∈ [0.6, 1.0] s) and the correlation matrix of those parts.
* ``velocity``: the particle-scale velocity δu_i = u_i − the Shepard mean of its fluid neighbours (re_n), RMS over
  the fluid and within 8 cm of sensor 2, at t = 0.3, 0.7 and 0.9 s.
* ``split``: from t = 0.7 s, 120 steps one at a time; the step-to-step change of the mean pressure of the PPE rows
  within 3 cm of sensor 2, and the part of it that the new right-hand side alone makes (the previous step's matrix
  solved with it); the rest is the matrix's (the particles' new arrangement).
* ``pieces``: from t = 0.7 s, 100 steps one at a time; the source of step k+1 split into A = D_k u^{k+1} (what the
  projection of step k left, D = (1/n0) Dn/Dt with step k's pairs), B = D_k (u^{k+1} − u^proj) (the stabilisation's
  edit), C = (D_{k+1} − D_k) u^{k+1} (the operator's change as the particles move), E = D_{k+1}(u* − u^{k+1})
  (gravity, viscosity) and F (ECS, the rest of the source); each part's pressure (the step's matrix solved with it
  alone, to 1e-10) averaged over the PPE rows within 3 cm of sensor 2: mean, std, step-to-step RMS, correlation
  with the total, and the part's RMS source there. R is the rest of the pressure (κ p^k, the Dirichlet values).

* ``surface``: from t = 0.7 s, 120 steps one at a time; each step's PPE (to 1e-10) solved again with parts of the
  previous step's free surface: its flags, blend weights φ and Dirichlet values p_D together (``all``), its flags
  and φ alone (``flags``), its p_D alone (``values``), its flags and φ on the rows that keep the thresholds (a wall
  or dummy neighbour this step or the last, ``flags_solid_rows``) or on the others (``flags_other_rows``). Prints
  the RMS of the change each makes to the mean pressure of the rows within 3 cm of sensor 2, beside the
  step-to-step RMS of that mean, and the flags that change per step (everywhere, within 15 cm of sensor 2, and of
  those the solid-touching rows) and the sum of |Δφ| within 15 cm. ``scheme.surface_blend=true`` reads the default.

    python3 benchmarks/noise_anatomy.py sensors|velocity|split|pieces|surface [key=value ...]
"""

from __future__ import annotations

import dataclasses
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jcmps import load_config, neighbors, operators as ops, ppe
from jcmps.probes import Probe
from jcmps.particles import FLUID, INACTIVE
from jcmps.scenes import tanks
from jcmps.signals import moving_average
from jcmps.simulation import Simulation
from jcmps.scheme import parts
from jcmps.step import Context, step
from pressure_noise import NOISE_AVERAGE, NOISE_WINDOW, run  # benchmarks/ is on the path of a script run from it

BASE = ["l0=0.01", "sensor_face=0.005", "run.progress=false", "scheme.surface_pressure=extrapolated",
        "scheme.surface_blend=false"]
FLOOR_X = (0.9, 1.2, 1.45)  # m


def sensors(extra):
    far_wall = tanks.far_wall_probes

    def with_floor(width, heights, radius, face=0.0):
        return far_wall(width, heights, radius, face) + tuple(
            Probe(f"floor{x}", x, 0.0, 0.5 * face, face=face, normal=(0.0, -1.0)) for x in FLOOR_X)

    tanks.far_wall_probes = with_floor
    try:
        _, res, _, _ = run("dam_break", BASE + ["run.t_end=1.0"] + extra)
    finally:
        tanks.far_wall_probes = far_wall
    t = np.asarray(res.records.time)
    win = (t >= NOISE_WINDOW[0]) & (t <= NOISE_WINDOW[1])
    hf, mean = {}, {}
    for name in res.probe_names:
        p = np.asarray(res.probe(name)[1])
        hf[name], mean[name] = (p - moving_average(t, p, NOISE_AVERAGE))[win], float(np.mean(p[win]))
    names = list(hf)
    print(json.dumps({"case": "sensors", "set": extra,
                      "noise_pa": {n: round(float(np.std(hf[n]))) for n in names},
                      "mean_pa": {n: round(mean[n]) for n in names},
                      "correlation": {a: [round(float(np.corrcoef(hf[a], hf[b])[0, 1]), 2) for b in names]
                                      for a in names}}))


def velocity(extra):
    sim = Simulation(load_config("dam_break", BASE + extra))
    sx, sy = sim.setup.probes[1].x, sim.setup.probes[1].y
    for t in (0.3, 0.7, 0.9):
        sim.run(t_end=t)  # from the current state to t
        s, model = sim.state, sim.model
        fluid = np.asarray(s.kind) == FLUID
        nl = neighbors.build(s.pos, s.kind != INACTIVE, model.grid, model.re_max)
        pairs = ops.pair_geometry(s.pos, nl.idx)
        w = np.asarray(ops.pair_weights(pairs, model.re_n, jnp.asarray(fluid)))
        j, u, pos = np.asarray(pairs.j), np.asarray(s.vel), np.asarray(s.pos)
        ws = w.sum(1)
        ok = fluid & (ws > 0)
        mean = np.stack([(w * u[c][j]).sum(1) / np.where(ws > 0, ws, 1) for c in range(2)])
        du, speed = np.hypot(*(u - mean)), np.hypot(*u)
        near = ok & (np.hypot(pos[0] - sx, pos[1] - sy) < 0.08)
        rms = lambda a, m: float(np.sqrt(np.mean(a[m] ** 2)))  # noqa: E731
        print(json.dumps({"case": "velocity", "t": t, "set": extra, "du_rms": rms(du, ok), "speed_rms": rms(speed, ok),
                          "du_rms_near": rms(du, near), "speed_rms_near": rms(speed, near), "n_near": int(near.sum())}))


def stepping(sets):
    """The dam break of ``BASE + sets`` run to t = 0.7 s: (sim, whole, upto), ``whole`` one jitted step of it and
    ``upto(name)`` the jitted step cut after phase ``name`` (its context)."""
    sim = Simulation(load_config("dam_break", BASE + sets))
    sim.run(t_end=0.7)
    phys, model = sim.physics, sim.model
    whole = jax.jit(lambda s: step(s, phys, model, phys.dt))

    def upto(name):
        return jax.jit(lambda s: step(s, phys, model, phys.dt, upto=name))

    return sim, whole, upto


def split(extra):
    sim, whole, upto_phase = stepping(extra)
    state, model = sim.state, sim.model
    upto = upto_phase("ppe_solve")

    @jax.jit
    def solve_with(system, j, b, p0):
        rhs = jnp.where(system.unknown, b / system.sqrt_diag, 0.0)
        return ppe.solve(system._replace(rhs=rhs), j, p0, model.solver, None, None).p

    sx, sy = sim.setup.probes[1].x, sim.setup.probes[1].y
    rows, prev = [], None  # prev: the last step's context
    for _ in range(120):
        c = upto(state)
        new, _ = whole(state)
        system = c["system"]
        b = system.rhs * system.sqrt_diag
        pos = np.asarray(c["pos_star"])
        near = (np.hypot(pos[0] - sx, pos[1] - sy) < 0.03) & np.asarray(system.unknown)
        if prev is not None:
            m = near & np.asarray(prev["system"].unknown)
            p_now, p_before = np.asarray(c["p"]), np.asarray(prev["p"])
            p_cross = np.asarray(solve_with(prev["system"], prev["pairs"].j, b, prev["p"]))  # last matrix, this rhs
            rows.append((p_now[m].mean() - p_before[m].mean(), p_cross[m].mean() - p_before[m].mean(),
                         p_now[m].mean() - p_cross[m].mean()))
        prev = c
        state = new
    r = np.sqrt(np.mean(np.array(rows) ** 2, axis=0))
    print(json.dumps({"case": "split", "set": extra, "steps": len(rows), "dp_rms_pa": float(r[0]),
                      "from_rhs_pa": float(r[1]), "from_matrix_pa": float(r[2])}))


def pieces(extra):
    sim, whole, upto = stepping(extra)
    state, model, dt = sim.state, sim.model, sim.physics.dt
    upto_solve, upto_projection = upto("ppe_solve"), upto("projection")
    tight = dataclasses.replace(model.solver, density_tol=0.0, tol=1e-10)

    @jax.jit
    def div(pairs, v):
        return ops.dndt_hs(pairs, v, model.re_ppe, None) / model.n0_ppe

    @jax.jit
    def respond(system, j, x):  # the pressure of source x alone
        rhs = jnp.where(system.unknown, x / dt / system.sqrt_diag, 0.0)
        return ppe.solve(system._replace(rhs=rhs), j, jnp.zeros_like(x), tight, None, None).p

    sx, sy = sim.setup.probes[1].x, sim.setup.probes[1].y
    names = ("A_left", "B_stabilise", "C_motion", "E_body", "F_ecs", "R_rest", "total")
    rows, prev = [], None  # prev: the last step's context and its projected velocity
    for _ in range(100):
        c = upto_solve(state)
        v_projected = upto_projection(state)["vel_new"]
        new, _ = whole(state)
        if prev is not None:
            c0, v0 = prev
            u1 = state.vel
            dk_proj, dk_u1 = div(c0["pairs"], v0), div(c0["pairs"], u1)
            d1_u1, d1_star = div(c["pairs"], u1), div(c["pairs"], c["vel_star"])
            parts = [dk_proj, dk_u1 - dk_proj, d1_u1 - dk_u1, d1_star - d1_u1, c["source"] - d1_star]
            system = c["system"]
            unknown = np.asarray(system.unknown)
            resp = [np.asarray(respond(system, c["pairs"].j, x)) for x in parts]
            p1 = np.where(unknown, np.asarray(c["p"]), 0.0)
            resp += [p1 - sum(resp), p1]
            pos = np.asarray(c["pos_star"])
            near = (np.hypot(pos[0] - sx, pos[1] - sy) < 0.03) & unknown
            rows.append([float(r[near].mean()) for r in resp]
                        + [float(np.sqrt(np.mean(np.asarray(x)[near] ** 2))) for x in parts])
        prev = (c, v_projected)
        state = new
    a = np.array(rows)
    total = a[:, len(names) - 1] - a[:, len(names) - 1].mean()
    out = {"case": "pieces", "set": extra, "steps": len(a)}
    for i, name in enumerate(names):
        x = a[:, i]
        out[name] = {"mean_pa": round(float(x.mean())), "std_pa": round(float(x.std())),
                     "step_rms_pa": round(float(np.sqrt(np.mean(np.diff(x) ** 2)))),
                     "corr_total": round(float(np.corrcoef(x - x.mean(), total)[0, 1]), 2) if x.std() > 0 else None}
        if i < 5:
            out[name]["source_rms_near"] = float(np.mean(a[:, len(names) + i]))
    print(json.dumps(out))


def surface(extra):
    sim, whole, upto_phase = stepping(extra)
    state, model, dt = sim.state, sim.model, sim.physics.dt
    sch = parts(model.scheme)
    upto = upto_phase("ppe_solve")
    tight = dataclasses.replace(model.solver, density_tol=0.0, tol=1e-10)

    @jax.jit
    def surface_of(c):  # the step's surface rows, blend weights φ (0 without the blend) and Dirichlet values p_D
        m = c["masks"]
        ctx = Context(m, jnp.asarray(dt), c["pos_star"], c["nl"], c["pairs"], c["geo"], c["vel_star"], None)
        phi = sch.surface.weights(c["pairs"], c["geo"], c["surface"], m, model)
        p_d = sch.surface.values(c["surface"], ctx, model, phi)
        zeros = jnp.zeros(m.fluid.shape)
        return (c["surface"], zeros if phi is None else phi, zeros if p_d is None else p_d,
                c["geo"].get("touches_solid", m.fluid & False))

    @jax.jit
    def solve_with(c, p_old, rows, phi, p_d):
        system = ppe.assemble(c["geo"]["lap_w"], c["pairs"].j, c["masks"].member, rows, c["rho"], c["kappa"],
                              c["source"], p_old, dt, sch.closed_compatibility, p_d, phi / (1.0 - phi))
        sol = ppe.solve(system, c["pairs"].j, p_old, tight, c["nl"].cell_xy, model.grid.shape)
        return jnp.where(system.unknown, sol.p, 0.0), system.unknown

    sx, sy = sim.setup.probes[1].x, sim.setup.probes[1].y
    rows, prev = [], None
    for _ in range(120):
        c = upto(state)
        cur = [np.asarray(x) for x in surface_of(c)]
        if prev is not None:
            pos = np.asarray(c["pos_star"])
            r = np.hypot(pos[0] - sx, pos[1] - sy)
            solid = cur[3] | prev[3]  # rows that keep the thresholds (a solid neighbour), this step or the last

            def mix(where):  # this step's surface, with the last step's flags and φ on the rows ``where``
                return (np.where(where, prev[0], cur[0]), np.where(where, prev[1], cur[1]), cur[2])

            variants = {"all": prev[:3], "flags": mix(True), "values": (cur[0], cur[1], prev[2]),
                        "flags_solid_rows": mix(solid), "flags_other_rows": mix(~solid)}
            own, unknown = (np.asarray(x) for x in solve_with(c, state.p, *cur[:3]))
            row = {"own": own[(r < 0.03) & unknown].mean()}
            for name, (f, w, d) in variants.items():
                p_v, unknown_v = (np.asarray(x) for x in solve_with(c, state.p, f, w, d))
                near = (r < 0.03) & unknown & unknown_v
                row[name] = p_v[near].mean() - own[near].mean()
            flipped = cur[0] != prev[0]
            row.update(flips=flipped.sum(), flips_15cm=(flipped & (r < 0.15)).sum(),
                       flips_15cm_solid=(flipped & solid & (r < 0.15)).sum(),
                       dphi_15cm=np.abs(cur[1] - prev[1])[r < 0.15].sum())
            rows.append(row)
        prev = cur
        state, _ = whole(state)
    a = {k: np.array([row[k] for row in rows], dtype=float) for k in rows[0]}
    out = {"case": "surface", "set": extra, "steps": len(rows), "mean_pa": round(float(a["own"].mean())),
           "step_rms_pa": round(float(np.sqrt(np.mean(np.diff(a["own"]) ** 2))))}
    for name in ("all", "flags", "values", "flags_solid_rows", "flags_other_rows"):
        out[f"change_rms_pa_{name}"] = round(float(np.sqrt(np.mean(a[name] ** 2))))
    for name in ("flips", "flips_15cm", "flips_15cm_solid", "dphi_15cm"):
        out[f"{name}_per_step"] = round(float(a[name].mean()), 2)
    print(json.dumps(out))


if __name__ == "__main__":
    cases = {"sensors": sensors, "velocity": velocity, "split": split, "pieces": pieces, "surface": surface}
    if len(sys.argv) < 2 or sys.argv[1] not in cases:
        sys.exit(__doc__)
    cases[sys.argv[1]](sys.argv[2:])
