"""Scenario files of tlqg, read in Python, and an independent numpy rollout.

This module is shared by the peer (`tlqg_casadi.py`) and the corpus
comparison (`corpus.py`). It reads a scenario file of the project's format
(docs/scenario.md) into a `Scenario`, and evaluates any control sequence by a
forward rollout in numpy, written from problem.md and tlqg-model's model
semantics, not from tlqg's code:

    x_{t+1} = f(x_t, u_t)
    P-_t = A P+_{t-1} A^T + Q,   Q = eps^2 dt diag(process_cov)  (G = sqrt(dt) I)
    P+_t = P-_t - P-_t H^T (H P-_t H^T + R(x_t))^{-1} H P-_t,  R = eps^2 diag(var_i(x_t))
    J = sum_{t=1..K} tr(P+_t) + u_{t-1}^T W_u u_{t-1}

with the Jacobians A = df/dx and H = dh/dx written out by hand (the batch
Kalman update; tlqg processes the measurements one at a time, which is the
same value). `violations` gives the constraint violations of the rolled-out
plan: goal ball (the whole state, radius r_g - goal_margin), control ball
(|u_t| <= r_u) and keep-out zones (|p(x_t) - o_j| >= rho_j + margin_j,
t = 1..K).

The model functions `step` and `measurements` are written once over an
operations namespace (`numpy` or `casadi`), so that the CasADi transcription
evaluates exactly the same formulas.

Usage (a quick check from the shell):

    python3 benches/peers/scenario_model.py FILE [plan.json]

prints the scenario's summary and, with a plan.json, the rollout's J and
violations of its controls next to the plan's own objective.
"""

import json
import math
import sys
import tomllib
from dataclasses import dataclass, field

import numpy as np

MODELS = {
    # kind: (nx, nu, heading index or None)
    "unicycle": (3, 2, 2),
    "bicycle": (4, 2, 2),
    "point": (2, 2, None),
    "double_integrator": (4, 2, None),
}


@dataclass
class Sensor:
    kind: str  # "range_bearing" or "position"
    base_var: float
    var_per_dist2: float
    landmarks: list = field(default_factory=list)  # range_bearing
    light: tuple = None  # position

    @property
    def nz(self):
        return 2 * len(self.landmarks) if self.kind == "range_bearing" else 2


@dataclass
class Scenario:
    name: str
    kind: str
    dt: float
    wheelbase: float
    eps: float
    initial_cov: np.ndarray
    process_cov: np.ndarray
    sensors: list
    start: np.ndarray
    goal: np.ndarray
    goal_radius: float
    goal_margin: float
    horizon: int
    control_radius: float
    control_weight: np.ndarray
    zones: list  # (center (2,), radius, margin)
    solver: dict

    @property
    def nx(self):
        return MODELS[self.kind][0]

    @property
    def nu(self):
        return MODELS[self.kind][1]

    @property
    def heading(self):
        return MODELS[self.kind][2]

    @property
    def nz(self):
        return sum(s.nz for s in self.sensors)

    @property
    def q(self):
        """Per-step process noise Q = eps^2 dt diag(Sigma_w) (G = sqrt(dt) I)."""
        return self.eps**2 * self.dt * np.diag(self.process_cov)

    @property
    def p0(self):
        return self.eps**2 * np.diag(self.initial_cov)


def load(path):
    """Reads a scenario file (docs/scenario.md). Checks only what this module
    needs; `tlqg check FILE` is the authority on validity."""
    with open(path, "rb") as f:
        d = tomllib.load(f)
    m = d["model"]
    kind = m["kind"]
    if kind not in MODELS:
        raise ValueError(f"{path}: unknown model kind {kind!r}")
    nx, nu, _ = MODELS[kind]
    n = d["noise"]
    t = d["task"]
    sensors = []
    for s in d["sensors"]:
        if s["kind"] == "range_bearing":
            sensors.append(Sensor("range_bearing", float(s["base_var"]), float(s["var_per_dist2"]),
                                  landmarks=[tuple(map(float, l)) for l in s["landmarks"]]))
        elif s["kind"] == "position":
            sensors.append(Sensor("position", float(s["base_var"]), float(s["var_per_dist2"]),
                                  light=tuple(map(float, s["light"]))))
        else:
            raise ValueError(f"{path}: unknown sensor kind {s['kind']!r}")
    zones = [(np.array(z["center"], float), float(z["radius"]), float(z.get("margin", 0.0)))
             for z in d.get("keep_out", [])]
    sc = Scenario(
        name=d.get("name", "scenario"),
        kind=kind,
        dt=float(m["dt"]),
        wheelbase=float(m.get("wheelbase", 0.0)),
        eps=float(n["eps"]),
        initial_cov=np.array(n["initial_cov"], float),
        process_cov=np.array(n["process_cov"], float),
        sensors=sensors,
        start=np.array(t["start"], float),
        goal=np.array(t["goal"], float),
        goal_radius=float(t["goal_radius"]),
        goal_margin=float(t.get("goal_margin", 0.0)),
        horizon=int(t["horizon"]),
        control_radius=float(t["control_radius"]),
        control_weight=np.array(t["control_weight"], float),
        zones=zones,
        solver=dict(d.get("solver", {})),
    )
    for what, v, k in [("noise.initial_cov", sc.initial_cov, nx), ("noise.process_cov", sc.process_cov, nx),
                       ("task.start", sc.start, nx), ("task.goal", sc.goal, nx),
                       ("task.control_weight", sc.control_weight, nu)]:
        if len(v) != k:
            raise ValueError(f"{path}: {what} has {len(v)} entries, the {kind} needs {k}")
    return sc


# ------------------------------------------------------------------ model
def step(sc, x, u, ops):
    """f(x, u) as a list of entries, over `ops` (numpy or casadi)."""
    dt = sc.dt
    if sc.kind == "unicycle":
        c, s = ops.cos(x[2]), ops.sin(x[2])
        return [x[0] + u[0] * c * dt, x[1] + u[0] * s * dt, x[2] + u[1] * dt]
    if sc.kind == "bicycle":
        c, s = ops.cos(x[2]), ops.sin(x[2])
        return [x[0] + u[0] * c * dt, x[1] + u[0] * s * dt,
                x[2] + u[0] * ops.tan(x[3]) * (dt / sc.wheelbase), x[3] + u[1] * dt]
    if sc.kind == "point":
        return [x[0] + u[0] * dt, x[1] + u[1] * dt]
    if sc.kind == "double_integrator":
        h = 0.5 * dt * dt
        return [x[0] + x[2] * dt + u[0] * h, x[1] + x[3] * dt + u[1] * h,
                x[2] + u[0] * dt, x[3] + u[1] * dt]
    raise ValueError(sc.kind)


def measurements(sc, x, ops):
    """[(h_i(x), var_i(x))] for every measurement component, in tlqg's order
    (sensors in file order; per landmark range then bearing). The variances
    are Sigma_v's, without the eps^2."""
    out = []
    for s in sc.sensors:
        if s.kind == "range_bearing":
            for lx, ly in s.landmarks:
                dx, dy = lx - x[0], ly - x[1]
                d2 = dx * dx + dy * dy
                var = s.base_var + s.var_per_dist2 * d2
                b = ops.arctan2(dy, dx) if ops is np else ops.atan2(dy, dx)
                if sc.heading is not None:
                    b = b - x[sc.heading]
                out += [(ops.sqrt(d2), var), (b, var)]
        else:
            lx, ly = s.light
            dx, dy = x[0] - lx, x[1] - ly
            var = s.base_var + s.var_per_dist2 * (dx * dx + dy * dy)
            out += [(x[0], var), (x[1], var)]
    return out


def jac_f(sc, x, u):
    """A = df/dx, by hand."""
    dt = sc.dt
    a = np.eye(sc.nx)
    if sc.kind == "unicycle":
        a[0, 2] = -dt * u[0] * math.sin(x[2])
        a[1, 2] = dt * u[0] * math.cos(x[2])
    elif sc.kind == "bicycle":
        a[0, 2] = -dt * u[0] * math.sin(x[2])
        a[1, 2] = dt * u[0] * math.cos(x[2])
        a[2, 3] = u[0] * (dt / sc.wheelbase) / math.cos(x[3]) ** 2
    elif sc.kind == "double_integrator":
        a[0, 2] = dt
        a[1, 3] = dt
    return a


def jac_h(sc, x):
    """H = dh/dx (nz x nx) and the variances var_i(x), by hand."""
    rows, var = [], []
    for s in sc.sensors:
        if s.kind == "range_bearing":
            for lx, ly in s.landmarks:
                dx, dy = lx - x[0], ly - x[1]
                d2 = dx * dx + dy * dy
                r = math.sqrt(d2)
                hr = np.zeros(sc.nx)
                hr[0], hr[1] = -dx / r, -dy / r
                hb = np.zeros(sc.nx)
                hb[0], hb[1] = dy / d2, -dx / d2
                if sc.heading is not None:
                    hb[sc.heading] = -1.0
                v = s.base_var + s.var_per_dist2 * d2
                rows += [hr, hb]
                var += [v, v]
        else:
            lx, ly = s.light
            hx = np.zeros(sc.nx)
            hx[0] = 1.0
            hy = np.zeros(sc.nx)
            hy[1] = 1.0
            v = s.base_var + s.var_per_dist2 * ((x[0] - lx) ** 2 + (x[1] - ly) ** 2)
            rows += [hx, hy]
            var += [v, v]
    return np.array(rows), np.array(var)


def cov_step(sc, p, x_prev, u_prev, x_next):
    """(P-_t, P+_t) from P+_{t-1}: predict with A(x_{t-1}, u_{t-1}), batch
    Kalman update with H(x_t), R(x_t)."""
    a = jac_f(sc, x_prev, u_prev)
    prior = a @ p @ a.T + sc.q
    prior = 0.5 * (prior + prior.T)
    h, var = jac_h(sc, x_next)
    s = h @ prior @ h.T + sc.eps**2 * np.diag(var)
    ph = prior @ h.T
    post = prior - ph @ np.linalg.solve(s, ph.T)
    return prior, 0.5 * (post + post.T)


@dataclass
class Rollout:
    states: np.ndarray  # (K+1, nx)
    covariances: np.ndarray  # (K+1, nx, nx), P+_0..P+_K
    objective: float
    trace: float
    effort: float


def rollout(sc, controls):
    """States, covariances and J of a control sequence (K x nu)."""
    u = np.asarray(controls, float).reshape(sc.horizon, sc.nu)
    xs = [sc.start.copy()]
    ps = [sc.p0]
    trace = effort = 0.0
    for t in range(sc.horizon):
        xn = np.array(step(sc, xs[-1], u[t], np), float)
        _, post = cov_step(sc, ps[-1], xs[-1], u[t], xn)
        xs.append(xn)
        ps.append(post)
        trace += float(np.trace(post))
        effort += float(u[t] @ (sc.control_weight * u[t]))
    return Rollout(np.array(xs), np.array(ps), trace + effort, trace, effort)


def violations(sc, controls, ro=None):
    """Constraint violations (positive when violated, 0 when they hold) of the
    rolled-out plan: goal ball (against r_g - goal_margin), control ball and
    each keep-out zone (against rho + margin), with the worst steps."""
    ro = ro or rollout(sc, controls)
    u = np.asarray(controls, float).reshape(sc.horizon, sc.nu)
    goal = max(0.0, float(np.linalg.norm(ro.states[-1] - sc.goal)) - (sc.goal_radius - sc.goal_margin))
    ctrl = max(0.0, float(np.max(np.linalg.norm(u, axis=1))) - sc.control_radius) if len(u) else 0.0
    zones = []
    for c, r, m in sc.zones:
        d = np.hypot(ro.states[1:, 0] - c[0], ro.states[1:, 1] - c[1])
        zones.append(max(0.0, float(np.max(r + m - d))))
    return {"goal": goal, "control": ctrl, "keep_out": zones,
            "max": max([goal, ctrl] + zones)}


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        sys.exit(2)
    sc = load(sys.argv[1])
    print(f"{sys.argv[1]}: {sc.kind}, K = {sc.horizon}, dt = {sc.dt}, eps = {sc.eps}, "
          f"nz = {sc.nz}, {len(sc.zones)} zone(s)")
    if len(sys.argv) > 2:
        with open(sys.argv[2]) as f:
            plan = json.load(f)
        ro = rollout(sc, plan["controls"])
        v = violations(sc, plan["controls"], ro)
        rel = abs(ro.objective - plan["objective"]) / abs(plan["objective"])
        print(f"rollout J = {ro.objective:.12g}, plan.json objective = {plan['objective']:.12g} "
              f"(relative difference {rel:.2e}); violations {v}")


if __name__ == "__main__":
    main()
