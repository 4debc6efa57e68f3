#!/usr/bin/env python3
"""Peer benchmark: the T-LQG "paper-car" problem solved with CasADi + IPOPT.

This is the reference transcription described in shared/design/problem.md
("as a new user would"): multiple shooting with decision variables
u_0..u_{K-1}, x_1..x_K and P+_1..P+_K (lower triangle, 6 entries each), the
dynamics and the covariance (EKF/Riccati) recursion as equality constraints,
exact Hessian, diag(P+) >= 0 bounds, bound_relax_factor = 0, default guess
(u = 0, states and covariances rolled out from xbar_0 with u = 0).

Prints exactly one JSON line on stdout.

Usage: python3 tlqg_casadi.py [--K 40] [--eps 1.0] [--repeat 1] [--verbose]
"""

import argparse
import json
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

# ---------------------------------------------------------------- scenario
NX, NU = 3, 2
X0 = np.array([2.0, -1.0, 0.0])
XG = np.array([3.0, 1.0, 0.0])
R_GOAL = 0.1
R_U = 1.5
W_U = 0.02 * np.eye(NU)
OBST_C = np.array([2.4, 0.1])
OBST_R = 0.4
LANDMARKS = [(1.2, 0.4), (4.0, 0.6)]
SIGMA_X0 = 0.01
SIGMA_W = 0.01
TOTAL_TIME = 4.0  # dt = 4 / K

# Lower-triangle index pairs for symmetric 3x3 storage.
TRIL = [(i, j) for i in range(NX) for j in range(i + 1)]  # 6 entries


def sym_from_vec(v):
    """3x3 symmetric SX matrix from a 6-vector (lower triangle, row-major)."""
    M = ca.SX.zeros(NX, NX)
    for k, (i, j) in enumerate(TRIL):
        M[i, j] = v[k]
        M[j, i] = v[k]
    return M


def vec_from_sym(M):
    return ca.vertcat(*[M[i, j] for (i, j) in TRIL])


def build_functions(dt, eps):
    """Symbolic dynamics f, sensor h, noise R and the one-step covariance map."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    px, py, th = x[0], x[1], x[2]
    v, om = u[0], u[1]

    f_expr = ca.vertcat(px + dt * v * ca.cos(th), py + dt * v * ca.sin(th), th + dt * om)

    h_parts, r_parts = [], []
    for lx, ly in LANDMARKS:
        dx, dy = lx - px, ly - py
        d2 = dx * dx + dy * dy
        h_parts += [ca.sqrt(d2), ca.atan2(dy, dx) - th]
        s = eps**2 * (0.01 + 0.1 * d2)
        r_parts += [s, s]
    h_expr = ca.vertcat(*h_parts)
    R_expr = ca.diag(ca.vertcat(*r_parts))

    A_expr = ca.jacobian(f_expr, x)
    H_expr = ca.jacobian(h_expr, x)

    f = ca.Function("f", [x, u], [f_expr])
    A = ca.Function("A", [x, u], [A_expr])
    H = ca.Function("H", [x], [H_expr])
    R = ca.Function("R", [x], [R_expr])

    # Covariance step: P+_{t-1} (vec), x_{t-1}, u_{t-1}, x_t -> P+_t (vec).
    Q = eps**2 * dt * SIGMA_W * np.eye(NX)  # G = sqrt(dt) I
    pv = ca.SX.sym("p", len(TRIL))
    xn = ca.SX.sym("xn", NX)
    P = sym_from_vec(pv)
    Ak = A(x, u)
    Pm = Ak @ P @ Ak.T + Q
    Hk = H(xn)
    S = Hk @ Pm @ Hk.T + R(xn)
    K_gain = Pm @ Hk.T  # P- H^T
    Pp = Pm - K_gain @ ca.solve(S, K_gain.T)
    cov = ca.Function("cov", [pv, x, u, xn], [vec_from_sym(Pp)])
    return f, cov


def build_nlp(K, eps):
    dt = TOTAL_TIME / K
    f, cov = build_functions(dt, eps)
    NP = len(TRIL)
    P0 = vec_from_sym(ca.DM(eps**2 * SIGMA_X0 * np.eye(NX)))

    U = [ca.SX.sym(f"u{t}", NU) for t in range(K)]
    X = [ca.SX.sym(f"x{t+1}", NX) for t in range(K)]
    Pv = [ca.SX.sym(f"P{t+1}", NP) for t in range(K)]

    # Decision vector and bounds (diag(P+) >= 0, everything else free).
    w, lbw, ubw = [], [], []
    diag_idx = [k for k, (i, j) in enumerate(TRIL) if i == j]
    for t in range(K):
        w += [U[t], X[t], Pv[t]]
        lbw += [-np.inf] * NU + [-np.inf] * NX
        ubw += [np.inf] * NU + [np.inf] * NX
        lp = [-np.inf] * NP
        for k in diag_idx:
            lp[k] = 0.0
        lbw += lp
        ubw += [np.inf] * NP

    J = 0
    g, lbg, ubg = [], [], []
    x_prev, p_prev = ca.DM(X0), P0
    for t in range(K):
        # dynamics and covariance recursion as equalities
        g.append(X[t] - f(x_prev, U[t]))
        lbg += [0.0] * NX
        ubg += [0.0] * NX
        g.append(Pv[t] - cov(p_prev, x_prev, U[t], X[t]))
        lbg += [0.0] * NP
        ubg += [0.0] * NP
        # control ball |u|^2 <= r_u^2
        g.append(ca.sumsqr(U[t]))
        lbg.append(-np.inf)
        ubg.append(R_U**2)
        # keep-out |p - o|^2 >= rho^2 (t = 1..K)
        g.append(ca.sumsqr(X[t][:2] - OBST_C))
        lbg.append(OBST_R**2)
        ubg.append(np.inf)
        # cost: tr(P+_t) + u_{t-1}^T W_u u_{t-1}
        J += sum(Pv[t][k] for k in diag_idx) + ca.bilin(ca.DM(W_U), U[t], U[t])
        x_prev, p_prev = X[t], Pv[t]
    # goal ball on the whole state
    g.append(ca.sumsqr(X[-1] - XG))
    lbg.append(-np.inf)
    ubg.append(R_GOAL**2)

    nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}

    # Default guess: u = 0, roll out states and covariances from xbar_0.
    w0 = []
    xk, pk = ca.DM(X0), P0
    u0 = ca.DM.zeros(NU)
    for t in range(K):
        xn = f(xk, u0)
        pk = cov(pk, xk, u0, xn)
        xk = xn
        w0 += [np.zeros(NU), np.array(xk).ravel(), np.array(pk).ravel()]
    w0 = np.concatenate(w0)

    return nlp, dict(x0=w0, lbx=np.array(lbw), ubx=np.array(ubw),
                     lbg=np.array(lbg), ubg=np.array(ubg))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, default=40, help="horizon (dt = 4/K)")
    ap.add_argument("--eps", type=float, default=1.0, help="noise scale")
    ap.add_argument("--repeat", type=int, default=1, help="solve N times, report min solve time")
    ap.add_argument("--verbose", action="store_true", help="IPOPT output on stderr")
    args = ap.parse_args()

    t_wall0 = time.perf_counter()
    nlp, bounds = build_nlp(args.K, args.eps)
    opts = {
        "ipopt.hessian_approximation": "exact",
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.print_level": 5 if args.verbose else 0,
        "print_time": bool(args.verbose),
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("solver", "ipopt", nlp, opts)

    best_time, sol, stats = np.inf, None, None
    for _ in range(max(1, args.repeat)):
        # IPOPT writes to fd 1; send it to stderr so stdout holds only JSON.
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(2, 1)
        try:
            t0 = time.perf_counter()
            sol = solver(**bounds)
            t1 = time.perf_counter()
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
        stats = solver.stats()
        t_solve = stats.get("t_wall_total", t1 - t0)
        best_time = min(best_time, t_solve)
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


if __name__ == "__main__":
    main()
