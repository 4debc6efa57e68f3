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
same value).

Model kinds: tlqg's unicycle, bicycle, point, double_integrator,
planar_quadrotor and quadrotor (tlqg-model's semantics: the quadrotors'
controls are deviations from hover, semi-implicit Euler), and one that
tlqg's scenario format does not have, `damped_point_mass` (built in Python
by `damped_point_mass_scenario`, for benches/peers/nxsweep.py: x = (p, v)
in R^D x R^D, u in R^D, v' = v + dt (u - c v), p' = p + dt v'). Sensor
kinds: tlqg's range_bearing, position, range_bearing_elevation and
position3, and the Python-only `position_nd` (z = p, all D components,
variance base_var + var_per_dist2 |p - light|^2, for the point mass).

`violations` gives the constraint violations of the rolled-out plan: goal
ball (the whole state, radius r_g - goal_margin), control ball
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
    # kind: (nx, nu, heading index or None); the damped point mass's sizes
    # depend on its dimension (Scenario.dim), None here.
    "unicycle": (3, 2, 2),
    "bicycle": (4, 2, 2),
    "point": (2, 2, None),
    "double_integrator": (4, 2, None),
    "planar_quadrotor": (6, 2, 2),  # heading: the pitch
    "quadrotor": (12, 4, 5),  # heading: the yaw
    "damped_point_mass": (None, None, None),
}

# The models whose position has a height (state index 2): the 3D sensors.
MODELS_3D = ("quadrotor",)

# Model parameters of the quadrotors and their defaults (tlqg-model's
# PlanarQuadrotor::new, Quadrotor::new).
QUAD_DEFAULTS = {
    "planar_quadrotor": {"mass": 0.486, "arm_length": 0.25, "inertia": 0.00383, "gravity": 9.81},
    "quadrotor": {"mass": 0.5, "inertia": (0.0023, 0.0023, 0.004), "gravity": 9.81},
}


@dataclass
class Sensor:
    kind: str  # "range_bearing", "position", "range_bearing_elevation", "position3", "position_nd"
    base_var: float
    var_per_dist2: float
    landmarks: list = field(default_factory=list)  # range_bearing (2D), range_bearing_elevation (3D)
    light: tuple = None  # position (2D), position3 (3D), position_nd (D)

    @property
    def nz(self):
        if self.kind == "range_bearing":
            return 2 * len(self.landmarks)
        if self.kind == "range_bearing_elevation":
            return 3 * len(self.landmarks)
        return len(self.indices)

    @property
    def indices(self):
        """The position sensors' measured state indices: (px, py), (px, py,
        pz) or the point mass's p (the first len(light) states)."""
        return {"position": (0, 1), "position3": (0, 1, 2)}.get(self.kind, tuple(range(len(self.light or ()))))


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
    # Quadrotors: mass (kg), arm_length (m, planar only), inertia (kg m^2:
    # one number planar, the diagonal (Ixx, Iyy, Izz) 3D), gravity (m/s^2).
    mass: float = 0.0
    arm_length: float = 0.0
    inertia: object = 0.0
    gravity: float = 0.0
    # The damped point mass: its dimension D and damping coefficient c.
    dim: int = 0
    damping: float = 0.0

    @property
    def nx(self):
        return 2 * self.dim if self.kind == "damped_point_mass" else MODELS[self.kind][0]

    @property
    def nu(self):
        return self.dim if self.kind == "damped_point_mass" else MODELS[self.kind][1]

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
    if kind not in MODELS or kind == "damped_point_mass":  # the point mass is Python-only
        raise ValueError(f"{path}: unknown model kind {kind!r}")
    nx, nu, _ = MODELS[kind]
    n = d["noise"]
    t = d["task"]
    sensors = []
    for s in d["sensors"]:
        sk = s["kind"]
        if sk in ("range_bearing_elevation", "position3") and kind not in MODELS_3D:
            raise ValueError(f"{path}: a {sk} sensor needs a 3D model (quadrotor), not {kind}")
        dim = 3 if sk in ("range_bearing_elevation", "position3") else 2
        if sk in ("range_bearing", "range_bearing_elevation"):
            lms = [tuple(map(float, l)) for l in s["landmarks"]]
            if any(len(l) != dim for l in lms):
                raise ValueError(f"{path}: {sk} landmarks have {dim} coordinates")
            sensors.append(Sensor(sk, float(s["base_var"]), float(s["var_per_dist2"]), landmarks=lms))
        elif sk in ("position", "position3"):
            light = tuple(map(float, s["light"]))
            if len(light) != dim:
                raise ValueError(f"{path}: a {sk} sensor's light has {dim} coordinates")
            sensors.append(Sensor(sk, float(s["base_var"]), float(s["var_per_dist2"]), light=light))
        else:
            raise ValueError(f"{path}: unknown sensor kind {sk!r}")
    quad = dict(QUAD_DEFAULTS.get(kind, {}))
    for k in quad:
        if k in m:
            quad[k] = tuple(map(float, m[k])) if isinstance(m[k], list) else float(m[k])
    if kind == "quadrotor" and not (isinstance(quad["inertia"], tuple) and len(quad["inertia"]) == 3):
        raise ValueError(f"{path}: a quadrotor's inertia is [Ixx, Iyy, Izz]")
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
        **quad,
    )
    for what, v, k in [("noise.initial_cov", sc.initial_cov, nx), ("noise.process_cov", sc.process_cov, nx),
                       ("task.start", sc.start, nx), ("task.goal", sc.goal, nx),
                       ("task.control_weight", sc.control_weight, nu)]:
        if len(v) != k:
            raise ValueError(f"{path}: {what} has {len(v)} entries, the {kind} needs {k}")
    return sc


def damped_point_mass_scenario(dim, *, dt, damping, eps, initial_cov, process_cov, light, base_var,
                               var_per_dist2, start, goal, goal_radius, horizon, control_radius,
                               control_weight, name=None):
    """A `damped_point_mass` scenario (Python-only, not a tlqg scenario file):
    x = (p, v), p, v in R^dim, u in R^dim, v' = v + dt (u - damping v),
    p' = p + dt v', sensed by a `position_nd` sensor (z = p, each component's
    variance base_var + var_per_dist2 |p - light|^2), no keep-out zones.
    Vectors are given in full (initial_cov, process_cov, start, goal: 2 dim
    entries; light: dim; control_weight: dim)."""
    arr = lambda v, n, what: _sized(np.array(v, float), n, what)  # noqa: E731
    return Scenario(
        name=name or f"damped-point-mass-{dim}d",
        kind="damped_point_mass",
        dt=float(dt),
        wheelbase=0.0,
        eps=float(eps),
        initial_cov=arr(initial_cov, 2 * dim, "initial_cov"),
        process_cov=arr(process_cov, 2 * dim, "process_cov"),
        sensors=[Sensor("position_nd", float(base_var), float(var_per_dist2),
                        light=tuple(arr(light, dim, "light")))],
        start=arr(start, 2 * dim, "start"),
        goal=arr(goal, 2 * dim, "goal"),
        goal_radius=float(goal_radius),
        goal_margin=0.0,
        horizon=int(horizon),
        control_radius=float(control_radius),
        control_weight=arr(control_weight, dim, "control_weight"),
        zones=[],
        solver={},
        dim=int(dim),
        damping=float(damping),
    )


def _sized(v, n, what):
    if v.shape != (n,):
        raise ValueError(f"{what} has shape {v.shape}, expected ({n},)")
    return v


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
    if sc.kind == "planar_quadrotor":
        # x = (px, pz, theta, vx, vz, omega), u = rotor thrusts (+x side, -x
        # side) minus mass g / 2 each; semi-implicit Euler.
        s, c = ops.sin(x[2]), ops.cos(x[2])
        a_t = (u[0] + u[1]) * (1.0 / sc.mass) + sc.gravity
        alpha = (u[0] - u[1]) * (sc.arm_length / sc.inertia)
        vx = x[3] - a_t * s * dt
        vz = x[4] + (a_t * c - sc.gravity) * dt
        om = x[5] + alpha * dt
        return [x[0] + vx * dt, x[1] + vz * dt, x[2] + om * dt, vx, vz, om]
    if sc.kind == "quadrotor":
        # x = (p, roll, pitch, yaw, v, body rates), u = (thrust - mass g,
        # torques); Euler's equations, Z-Y-X angles, semi-implicit Euler.
        ix, iy, iz = sc.inertia
        sr, cr = ops.sin(x[3]), ops.cos(x[3])
        sp, cp = ops.sin(x[4]), ops.cos(x[4])
        sy, cy = ops.sin(x[5]), ops.cos(x[5])
        p, q, r = x[9], x[10], x[11]
        p1 = p + (u[1] + q * r * (iy - iz)) * (dt / ix)
        q1 = q + (u[2] + r * p * (iz - ix)) * (dt / iy)
        r1 = r + (u[3] + p * q * (ix - iy)) * (dt / iz)
        w = sr * q1 + cr * r1
        roll = x[3] + (p1 + w * sp / cp) * dt
        pitch = x[4] + (cr * q1 - sr * r1) * dt
        yaw = x[5] + w / cp * dt
        a_t = u[0] * (1.0 / sc.mass) + sc.gravity
        vx = x[6] + a_t * (cy * sp * cr + sy * sr) * dt
        vy = x[7] + a_t * (sy * sp * cr - cy * sr) * dt
        vz = x[8] + (a_t * cp * cr - sc.gravity) * dt
        return [x[0] + vx * dt, x[1] + vy * dt, x[2] + vz * dt, roll, pitch, yaw, vx, vy, vz, p1, q1, r1]
    if sc.kind == "damped_point_mass":
        d = sc.dim
        v1 = [x[d + i] + (u[i] - x[d + i] * sc.damping) * dt for i in range(d)]
        return [x[i] + v1[i] * dt for i in range(d)] + v1
    raise ValueError(sc.kind)


def _atan2(ops, y, x):
    return ops.arctan2(y, x) if ops is np else ops.atan2(y, x)


def measurements(sc, x, ops):
    """[(h_i(x), var_i(x))] for every measurement component, in tlqg's order
    (sensors in file order; per landmark range then bearing, then the
    elevation for range_bearing_elevation). The variances are Sigma_v's,
    without the eps^2."""
    out = []
    for s in sc.sensors:
        if s.kind == "range_bearing":
            for lx, ly in s.landmarks:
                dx, dy = lx - x[0], ly - x[1]
                d2 = dx * dx + dy * dy
                var = s.base_var + s.var_per_dist2 * d2
                b = _atan2(ops, dy, dx)
                if sc.heading is not None:
                    b = b - x[sc.heading]
                out += [(ops.sqrt(d2), var), (b, var)]
        elif s.kind == "range_bearing_elevation":
            # (px, py, pz) = x[0..3]; bearing relative to the yaw, elevation
            # atan2(dz, |(dx, dy)|).
            for lx, ly, lz in s.landmarks:
                dx, dy, dz = lx - x[0], ly - x[1], lz - x[2]
                h2 = dx * dx + dy * dy
                d2 = h2 + dz * dz
                var = s.base_var + s.var_per_dist2 * d2
                b = _atan2(ops, dy, dx)
                if sc.heading is not None:
                    b = b - x[sc.heading]
                out += [(ops.sqrt(d2), var), (b, var), (_atan2(ops, dz, ops.sqrt(h2)), var)]
        else:  # position, position3, position_nd: z = x[indices]
            idx = s.indices
            d2 = 0
            for k, i in enumerate(idx):
                d2 = d2 + (x[i] - s.light[k]) * (x[i] - s.light[k])
            var = s.base_var + s.var_per_dist2 * d2
            out += [(x[i], var) for i in idx]
    return out


def _quadrotor_jac(sc, x, u):
    """A = df/dx of the 3D quadrotor, by the chain rule written out."""
    n, dt = 12, sc.dt
    e = np.eye(n)
    ix, iy, iz = sc.inertia
    p, q, r = x[9], x[10], x[11]
    sr, cr = math.sin(x[3]), math.cos(x[3])
    sp, cp = math.sin(x[4]), math.cos(x[4])
    sy, cy = math.sin(x[5]), math.cos(x[5])
    dsr, dcr = cr * e[3], -sr * e[3]
    dsp, dcp = cp * e[4], -sp * e[4]
    dsy, dcy = cy * e[5], -sy * e[5]
    p1 = p + (u[1] + q * r * (iy - iz)) * (dt / ix)
    q1 = q + (u[2] + r * p * (iz - ix)) * (dt / iy)
    r1 = r + (u[3] + p * q * (ix - iy)) * (dt / iz)
    dp1 = e[9] + (dt / ix) * (iy - iz) * (r * e[10] + q * e[11])
    dq1 = e[10] + (dt / iy) * (iz - ix) * (p * e[11] + r * e[9])
    dr1 = e[11] + (dt / iz) * (ix - iy) * (q * e[9] + p * e[10])
    w = sr * q1 + cr * r1
    dw = q1 * dsr + sr * dq1 + r1 * dcr + cr * dr1
    # roll = x3 + (p1 + w sp / cp) dt, pitch = x4 + (cr q1 - sr r1) dt,
    # yaw = x5 + w / cp dt
    droll = e[3] + dt * (dp1 + (dw * sp + w * dsp) / cp - (w * sp / cp**2) * dcp)
    dpitch = e[4] + dt * (q1 * dcr + cr * dq1 - r1 * dsr - sr * dr1)
    dyaw = e[5] + dt * (dw / cp - (w / cp**2) * dcp)
    a_t = u[0] / sc.mass + sc.gravity
    # v' = v + a_t (R e_z) dt - g e_z dt
    dbx = sp * cr * dcy + cy * cr * dsp + cy * sp * dcr + sr * dsy + sy * dsr
    dby = sp * cr * dsy + sy * cr * dsp + sy * sp * dcr - sr * dcy - cy * dsr
    dbz = cr * dcp + cp * dcr
    dvx = e[6] + a_t * dt * dbx
    dvy = e[7] + a_t * dt * dby
    dvz = e[8] + a_t * dt * dbz
    return np.array([e[0] + dt * dvx, e[1] + dt * dvy, e[2] + dt * dvz, droll, dpitch, dyaw,
                     dvx, dvy, dvz, dp1, dq1, dr1])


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
    elif sc.kind == "planar_quadrotor":
        a_t = (u[0] + u[1]) / sc.mass + sc.gravity
        s, c = math.sin(x[2]), math.cos(x[2])
        # vx' row: d/dtheta = -a_t cos dt; vz' row: d/dtheta = -a_t sin dt
        a[3, 2] = -a_t * c * dt
        a[4, 2] = -a_t * s * dt
        a[0] = dt * a[3] + np.eye(6)[0]
        a[1] = dt * a[4] + np.eye(6)[1]
        a[2, 5] = dt  # theta' = theta + dt omega'
    elif sc.kind == "quadrotor":
        a = _quadrotor_jac(sc, x, u)
    elif sc.kind == "damped_point_mass":
        d, k = sc.dim, 1.0 - sc.damping * dt
        for i in range(d):
            a[d + i, d + i] = k
            a[i, d + i] = dt * k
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
        elif s.kind == "range_bearing_elevation":
            for lx, ly, lz in s.landmarks:
                dx, dy, dz = lx - x[0], ly - x[1], lz - x[2]
                h2 = dx * dx + dy * dy
                d2 = h2 + dz * dz
                r, rh = math.sqrt(d2), math.sqrt(h2)
                hr = np.zeros(sc.nx)
                hr[0], hr[1], hr[2] = -dx / r, -dy / r, -dz / r
                hb = np.zeros(sc.nx)
                hb[0], hb[1] = dy / h2, -dx / h2
                if sc.heading is not None:
                    hb[sc.heading] = -1.0
                # elevation atan2(dz, rh): d/d(dz) = rh / d2, d/d(rh) = -dz / d2,
                # d(rh)/d(dx) = dx / rh; and d(dx)/d(px) = -1.
                he = np.zeros(sc.nx)
                he[0], he[1], he[2] = dz * dx / (d2 * rh), dz * dy / (d2 * rh), -rh / d2
                v = s.base_var + s.var_per_dist2 * d2
                rows += [hr, hb, he]
                var += [v, v, v]
        else:
            idx = s.indices
            v = s.base_var + s.var_per_dist2 * sum((x[i] - s.light[k]) ** 2 for k, i in enumerate(idx))
            for i in idx:
                row = np.zeros(sc.nx)
                row[i] = 1.0
                rows.append(row)
                var.append(v)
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
