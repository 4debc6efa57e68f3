#!/usr/bin/env python3
"""Peer benchmark: T-LQG planning problems solved with CasADi + IPOPT.

This is the reference transcription described in shared/design/problem.md
("as a new user would"): multiple shooting with decision variables
u_0..u_{K-1}, x_1..x_K and P+_1..P+_K (lower triangle, nx (nx + 1) / 2
entries each), the dynamics and the covariance (EKF/Riccati) recursion as
equality constraints, exact Hessian, diag(P+) >= 0 bounds,
bound_relax_factor = 0, default guess (u = 0, states and covariances rolled
out from xbar_0 with u = 0). The control ball, the keep-out zones (with
their margins) and the goal ball (with its margin) are squared-norm
inequalities: |u_t|^2 <= r_u^2, |p(x_t) - o_j|^2 >= (rho_j + m_j)^2 for
t = 1..K, |x_K - x_g|^2 <= (r_g - m_g)^2.

Two modes:

* Paper-car (default; what compare.py runs): the paper's scenario
  (scenarios/paper_car.toml) with horizon K and dt = 4 / K. Prints exactly
  one JSON line on stdout (K, eps, status, iterations, objective,
  solve_time_s, wall_time_s).

* --scenario FILE [FILE ...]: any scenario file of the project's format
  (docs/scenario.md: unicycle, bicycle, point, double_integrator,
  planar_quadrotor, quadrotor; range_bearing, position,
  range_bearing_elevation and position3 sensors, stacked; keep-out zones
  with margins; goal margin; control weights; eps; K). Writes one JSON line per file, on
  stdout or appended to --jsonl: file, status (IPOPT's return status),
  success (status is Solve_Succeeded), J (re-evaluated by the independent
  numpy rollout of scenario_model.py at IPOPT's controls), J_ipopt (IPOPT's
  own objective value), violation (the rollout's constraint violations),
  iterations, solve_time_s (IPOPT's wall time, t_wall_total, without
  building the expression graph), build_time_s, load_average (the machine's
  1-minute load average after the solve), and the controls. A file's
  [solver] section is ignored (those settings are tlqg's).

* --scenario FILE --check-plan PLAN_JSON: no solve; the NLP's objective
  and constraints evaluated at tlqg's plan (its controls, states and
  covariances as the decision vector): one JSON line with both objectives,
  their relative difference, the largest equality residual (dynamics and
  covariance recursion) and the largest inequality violation. The check that
  the two transcriptions describe the same problem.

IPOPT options: max_iter 3000 (--max-iter), max_wall_time 120 s
(--max-wall-time), everything else IPOPT's default.

Usage:
    python3 tlqg_casadi.py [--K 40] [--eps 1.0] [--repeat 1] [--verbose]
    python3 tlqg_casadi.py --scenario FILE [FILE ...] [--jsonl OUT] [--repeat 1]
                           [--max-iter 3000] [--max-wall-time 120] [--verbose]
    python3 tlqg_casadi.py --scenario FILE --check-plan OUT/plan.json
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

try:
    import casadi as ca
except ImportError:  # install on first use (PyPI only)
    subprocess.check_call(
        [sys.executable, "-m", "pip", "install", "--quiet", "casadi"],
        stdout=sys.stderr,
    )
    import casadi as ca
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import scenario_model as sm  # noqa: E402

PAPER_CAR = os.path.join(ROOT, "scenarios", "paper_car.toml")
PAPER_TOTAL_TIME = 4.0  # paper-car mode: dt = 4 / K


def tril(nx):
    """Lower-triangle index pairs (row-major) for symmetric storage."""
    return [(i, j) for i in range(nx) for j in range(i + 1)]


def sym_from_vec(v, nx):
    M = ca.SX.zeros(nx, nx)
    for k, (i, j) in enumerate(tril(nx)):
        M[i, j] = v[k]
        M[j, i] = v[k]
    return M


def vec_from_sym(M, nx):
    return ca.vertcat(*[M[i, j] for (i, j) in tril(nx)])


def build_functions(sc):
    """Symbolic dynamics f and the one-step covariance map of a scenario."""
    nx, nu = sc.nx, sc.nu
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    f_expr = ca.vertcat(*sm.step(sc, [x[i] for i in range(nx)], [u[i] for i in range(nu)], ca))
    meas = sm.measurements(sc, [x[i] for i in range(nx)], ca)
    h_expr = ca.vertcat(*[m[0] for m in meas])
    R_expr = ca.diag(ca.vertcat(*[sc.eps**2 * m[1] for m in meas]))

    A_expr = ca.jacobian(f_expr, x)
    H_expr = ca.jacobian(h_expr, x)
    f = ca.Function("f", [x, u], [f_expr])
    A = ca.Function("A", [x, u], [A_expr])
    H = ca.Function("H", [x], [H_expr])
    R = ca.Function("R", [x], [R_expr])

    # Covariance step: P+_{t-1} (vec), x_{t-1}, u_{t-1}, x_t -> P+_t (vec).
    Q = sc.q  # eps^2 dt diag(Sigma_w): G = sqrt(dt) I
    pv = ca.SX.sym("p", len(tril(nx)))
    xn = ca.SX.sym("xn", nx)
    P = sym_from_vec(pv, nx)
    Ak = A(x, u)
    Pm = Ak @ P @ Ak.T + Q
    Hk = H(xn)
    S = Hk @ Pm @ Hk.T + R(xn)
    K_gain = Pm @ Hk.T  # P- H^T
    Pp = Pm - K_gain @ ca.solve(S, K_gain.T)
    cov = ca.Function("cov", [pv, x, u, xn], [vec_from_sym(Pp, nx)])
    return f, cov


def build_nlp(sc):
    """The multiple-shooting NLP of a scenario and its bounds and default guess."""
    nx, nu, K = sc.nx, sc.nu, sc.horizon
    f, cov = build_functions(sc)
    TR = tril(nx)
    NP = len(TR)
    P0 = vec_from_sym(ca.DM(sc.p0), nx)
    W_U = np.diag(sc.control_weight)

    U = [ca.SX.sym(f"u{t}", nu) for t in range(K)]
    X = [ca.SX.sym(f"x{t+1}", nx) for t in range(K)]
    Pv = [ca.SX.sym(f"P{t+1}", NP) for t in range(K)]

    # Decision vector and bounds (diag(P+) >= 0, everything else free).
    w, lbw, ubw = [], [], []
    diag_idx = [k for k, (i, j) in enumerate(TR) if i == j]
    for t in range(K):
        w += [U[t], X[t], Pv[t]]
        lbw += [-np.inf] * nu + [-np.inf] * nx
        ubw += [np.inf] * nu + [np.inf] * nx
        lp = [-np.inf] * NP
        for k in diag_idx:
            lp[k] = 0.0
        lbw += lp
        ubw += [np.inf] * NP

    J = 0
    g, lbg, ubg = [], [], []
    x_prev, p_prev = ca.DM(sc.start), P0
    for t in range(K):
        # dynamics and covariance recursion as equalities
        g.append(X[t] - f(x_prev, U[t]))
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        g.append(Pv[t] - cov(p_prev, x_prev, U[t], X[t]))
        lbg += [0.0] * NP
        ubg += [0.0] * NP
        # control ball |u|^2 <= r_u^2
        g.append(ca.sumsqr(U[t]))
        lbg.append(-np.inf)
        ubg.append(sc.control_radius**2)
        # keep-out |p - o|^2 >= (rho + margin)^2 (t = 1..K)
        for c, r, m in sc.zones:
            g.append(ca.sumsqr(X[t][:2] - c))
            lbg.append((r + m) ** 2)
            ubg.append(np.inf)
        # cost: tr(P+_t) + u_{t-1}^T W_u u_{t-1}
        J += sum(Pv[t][k] for k in diag_idx) + ca.bilin(ca.DM(W_U), U[t], U[t])
        x_prev, p_prev = X[t], Pv[t]
    # goal ball on the whole state, backed off by the goal margin
    g.append(ca.sumsqr(X[-1] - sc.goal))
    lbg.append(-np.inf)
    ubg.append((sc.goal_radius - sc.goal_margin) ** 2)

    nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}

    # Default guess: u = 0, roll out states and covariances from xbar_0.
    w0 = []
    xk, pk = ca.DM(sc.start), P0
    u0 = ca.DM.zeros(nu)
    for t in range(K):
        xn = f(xk, u0)
        pk = cov(pk, xk, u0, xn)
        xk = xn
        w0 += [np.zeros(nu), np.array(xk).ravel(), np.array(pk).ravel()]
    w0 = np.concatenate(w0)

    return nlp, dict(x0=w0, lbx=np.array(lbw), ubx=np.array(ubw),
                     lbg=np.array(lbg), ubg=np.array(ubg))


def controls_of(sc, xopt):
    """The controls u_0..u_{K-1} from IPOPT's decision vector."""
    stride = sc.nu + sc.nx + len(tril(sc.nx))
    v = np.asarray(xopt).ravel()
    return np.array([v[t * stride: t * stride + sc.nu] for t in range(sc.horizon)])


def solve(sc, args):
    """Builds and solves one scenario; returns (sol, stats, best solve time, build time)."""
    t0 = time.perf_counter()
    nlp, bounds = build_nlp(sc)
    opts = {
        "ipopt.hessian_approximation": "exact",
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.max_iter": args.max_iter,
        "ipopt.max_wall_time": args.max_wall_time,
        "ipopt.print_level": 5 if args.verbose else 0,
        "print_time": bool(args.verbose),
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("solver", "ipopt", nlp, opts)
    t_build = time.perf_counter() - t0

    best_time, sol, stats = np.inf, None, None
    for _ in range(max(1, args.repeat)):
        # IPOPT writes to fd 1; send it to stderr so stdout holds only JSON.
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(2, 1)
        try:
            t1 = time.perf_counter()
            sol = solver(**bounds)
            t2 = time.perf_counter()
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
        stats = solver.stats()
        best_time = min(best_time, stats.get("t_wall_total", t2 - t1))
    return sol, stats, best_time, t_build


def finite_or_none(v):
    return v if v is not None and math.isfinite(v) else None


def scenario_line(path, args):
    """One reference line for one scenario file."""
    name = os.path.relpath(path, ROOT) if os.path.abspath(path).startswith(ROOT + os.sep) else path
    sc = sm.load(path)
    try:
        sol, stats, t_solve, t_build = solve(sc, args)
    except RuntimeError as e:  # CasADi raises on evaluation errors it cannot recover from
        return {"file": name, "solver": "casadi-ipopt", "status": f"error: {e}", "success": False,
                "J": None, "J_ipopt": None, "violation": None, "iterations": None,
                "solve_time_s": None, "build_time_s": None, "controls": None}
    u = controls_of(sc, sol["x"])
    ro = sm.rollout(sc, u)
    viol = sm.violations(sc, u, ro)
    status = stats.get("return_status")
    return {
        "file": name,
        "solver": "casadi-ipopt",
        "load_average": os.getloadavg()[0],
        "status": status,
        "success": status == "Solve_Succeeded",
        "J": finite_or_none(ro.objective),
        "J_ipopt": finite_or_none(float(sol["f"])),
        "violation": viol,
        "iterations": stats.get("iter_count"),
        "solve_time_s": t_solve,
        "build_time_s": t_build,
        "controls": u.tolist(),
    }


def check_plan(path, plan_path):
    """The NLP's objective and constraints at a tlqg plan (plan.json's
    controls, states and covariances as the decision vector): the check that
    this transcription and tlqg's solve the same problem."""
    sc = sm.load(path)
    with open(plan_path) as f:
        plan = json.load(f)
    nlp, bounds = build_nlp(sc)
    w = []
    for t in range(sc.horizon):
        P = np.array(plan["covariances"][t + 1])
        w += [plan["controls"][t], plan["states"][t + 1], [P[i, j] for (i, j) in tril(sc.nx)]]
    w = np.concatenate([np.asarray(v, float) for v in w])
    fg = ca.Function("fg", [nlp["x"]], [nlp["f"], nlp["g"]])
    fv, gv = fg(w)
    fv, gv = float(fv), np.array(gv).ravel()
    lbg, ubg = bounds["lbg"], bounds["ubg"]
    eq = lbg == ubg
    eq_res = float(np.max(np.abs(gv[eq] - lbg[eq]))) if eq.any() else 0.0
    ineq = np.maximum(lbg - gv, gv - ubg)[~eq]
    out = {"file": path, "plan": plan_path, "J_casadi": fv, "objective": plan["objective"],
           "relative_difference": abs(fv - plan["objective"]) / abs(plan["objective"]),
           "max_equality_residual": eq_res,
           "max_inequality_violation": float(max(0.0, ineq.max())) if ineq.size else 0.0}
    print(json.dumps(out, separators=(",", ":")))


def paper_car(args):
    sc = sm.load(PAPER_CAR)
    sc.horizon = args.K
    sc.dt = PAPER_TOTAL_TIME / args.K
    sc.eps = args.eps
    t_wall0 = time.perf_counter()
    sol, stats, best_time, _ = solve(sc, args)
    t_wall = time.perf_counter() - t_wall0
    out = {
        "solver": "casadi-ipopt",
        "K": args.K,
        "eps": args.eps,
        "status": stats.get("return_status"),
        "iterations": stats.get("iter_count"),
        "objective": float(sol["f"]),
        "solve_time_s": best_time,
        "wall_time_s": t_wall,
    }
    print(json.dumps(out, separators=(",", ":")))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--K", type=int, default=40, help="paper-car horizon (dt = 4/K)")
    ap.add_argument("--eps", type=float, default=1.0, help="paper-car noise scale")
    ap.add_argument("--scenario", nargs="+", metavar="FILE", help="scenario files to solve instead of paper-car")
    ap.add_argument("--check-plan", metavar="PLAN_JSON",
                    help="with one --scenario FILE: evaluate the NLP at tlqg's plan.json instead of solving")
    ap.add_argument("--jsonl", metavar="OUT", help="append the --scenario lines to this file (default: stdout)")
    ap.add_argument("--repeat", type=int, default=1, help="solve N times, report min solve time")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT max_iter (default 3000)")
    ap.add_argument("--max-wall-time", type=float, default=120.0, help="IPOPT max_wall_time in s (default 120)")
    ap.add_argument("--verbose", action="store_true", help="IPOPT output on stderr")
    args = ap.parse_args()

    if args.check_plan:
        if not args.scenario or len(args.scenario) != 1:
            ap.error("--check-plan needs exactly one --scenario FILE")
        check_plan(args.scenario[0], args.check_plan)
        return
    if not args.scenario:
        paper_car(args)
        return
    out = open(args.jsonl, "a") if args.jsonl else sys.stdout
    try:
        for i, path in enumerate(args.scenario):
            line = scenario_line(path, args)
            out.write(json.dumps(line, separators=(",", ":")) + "\n")
            out.flush()
            if args.jsonl:
                print(f"[{i + 1}/{len(args.scenario)}] {line['file']}: {line['status']}, "
                      f"J = {line['J']}, {line['iterations']} iterations, {line['solve_time_s']:.3f} s"
                      if line["solve_time_s"] is not None else
                      f"[{i + 1}/{len(args.scenario)}] {line['file']}: {line['status']}",
                      file=sys.stderr, flush=True)
    finally:
        if args.jsonl:
            out.close()


if __name__ == "__main__":
    main()
