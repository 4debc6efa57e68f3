#!/usr/bin/env python3
"""tlqg against CasADi + IPOPT as the state dimension grows (issue 24).

The problem is benches/nxsweep.rs's (its header comment states it exactly):
a damped point mass in D = 1..6 dimensions (nx = 2 D = 2..12, nu = D),
v' = v + dt (u - 0.5 v), p' = p + dt v', dt = 0.1, a position sensor whose
noise variance is 0.01 + 0.1 |p - b|^2 with the beacon b = (1, ..., 1),
from rest at the origin to rest at (2, 0, ..., 0) (goal ball 0.1 on the
whole state), control ball 1.5, W_u = 0.02 I, K = 40, eps = 1, Sigma_x0 =
Sigma_w = 0.01 I, no keep-out zones. This script builds the same problem as
a `damped_point_mass` scenario of scenario_model.py (POINT_MASS below) and
solves it with tlqg_casadi.py's transcription and IPOPT options (multiple
shooting, exact Hessian, diag(P+) >= 0, bound_relax_factor = 0, default
guess u = 0, max_iter 3000, max_wall_time --max-wall-time).

Two more rows: the quadrotor scenario files scenarios/planar_quadrotor.toml
(nx = 6) and scenarios/quadrotor.toml (nx = 12), tlqg by its CLI (`tlqg
plan FILE --out DIR`, default settings, plan.json's solve_time_s) and IPOPT
by tlqg_casadi.py's --scenario transcription.

Per row: tlqg's time (best of --repeat solves; all attempts of `solve`) and
iterations (all attempts), IPOPT's (best of --repeat solves, t_wall_total,
without building the expression graph) and iterations, the time per
iteration of each, the ratios IPOPT / tlqg of the time per iteration and
of the total time, and |J_tlqg / J_IPOPT - 1| with J_tlqg tlqg's reported
objective and J_IPOPT the numpy rollout (scenario_model.py) of IPOPT's
controls. A solver that does not succeed has its status in its cells. The
numpy rollout of tlqg's controls is also compared with tlqg's objective
(the transcription check: both sides solve the same problem).

tlqg's side: `cargo bench --profile regress --bench nxsweep -- --repeat N
NX` for each nx (or --tlqg-bench PATH, an already built bench executable),
and --tlqg PATH (default $CARGO_TARGET_DIR/regress/tlqg, else
target/regress/tlqg; `cargo build --profile regress --bin tlqg`) for the
scenario files. Each row runs tlqg, then IPOPT, back to back.

With --markdown FILE the table replaces the `nx-sweep` section of FILE
(docs/benchmarks.md), headed by the machine, the date and the command.

Usage:
    python3 benches/peers/nxsweep.py [--repeat 3] [--tlqg-bench PATH] [--tlqg PATH]
        [--max-wall-time 300] [--no-scenarios] [--markdown docs/benchmarks.md] [NX ...]
    (NX: only these point-mass rows, of 2 4 6 8 10 12)
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import types

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import scenario_model as sm  # noqa: E402
import tlqg_casadi as tc  # noqa: E402
from mdsection import header, write_section  # noqa: E402

# benches/nxsweep.rs's problem, for D = 1..6 (the same numbers as its header).
POINT_MASS = dict(
    dt=0.1,
    damping=0.5,
    eps=1.0,
    initial_var=0.01,
    process_var=0.01,
    beacon=1.0,  # every coordinate of the beacon b
    base_var=0.01,
    var_per_dist2=0.1,
    goal_x=2.0,  # p_g = (goal_x, 0, ..., 0), v_g = 0
    goal_radius=0.1,
    horizon=40,
    control_radius=1.5,
    control_weight=0.02,
)

SCENARIOS = [(6, "scenarios/planar_quadrotor.toml"), (12, "scenarios/quadrotor.toml")]


def point_mass(dim):
    """The D-dimensional problem of benches/nxsweep.rs as a scenario_model Scenario."""
    c = POINT_MASS
    nx = 2 * dim
    goal = np.zeros(nx)
    goal[0] = c["goal_x"]
    return sm.damped_point_mass_scenario(
        dim, dt=c["dt"], damping=c["damping"], eps=c["eps"],
        initial_cov=[c["initial_var"]] * nx, process_cov=[c["process_var"]] * nx,
        light=[c["beacon"]] * dim, base_var=c["base_var"], var_per_dist2=c["var_per_dist2"],
        start=np.zeros(nx), goal=goal, goal_radius=c["goal_radius"], horizon=c["horizon"],
        control_radius=c["control_radius"], control_weight=[c["control_weight"]] * dim)


def json_lines(text):
    return [json.loads(l) for l in text.splitlines() if l.strip().startswith("{")]


def default_tlqg():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "regress", "tlqg")


def tlqg_bench(args, nx):
    """benches/nxsweep.rs's line for one nx."""
    if args.tlqg_bench:
        cmd = [args.tlqg_bench]
    else:
        cmd = ["cargo", "bench", "--quiet", "--profile", "regress", "--bench", "nxsweep", "--"]
    p = subprocess.run(cmd + ["--repeat", str(args.repeat), str(nx)], cwd=ROOT,
                       capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"nxsweep bench failed (exit {p.returncode}):\n{p.stderr.strip()}")
    (line,) = [r for r in json_lines(p.stdout) if r["nx"] == nx]
    return line


def tlqg_cli(args, path):
    """`tlqg plan FILE`, best of --repeat runs by plan.json's solve_time_s."""
    if not os.path.exists(args.tlqg):
        sys.exit(f"{args.tlqg} does not exist: `cargo build --profile regress --bin tlqg`, or give --tlqg PATH")
    best = None
    work = tempfile.mkdtemp(prefix="nxsweep-")
    try:
        for _ in range(max(1, args.repeat)):
            out = os.path.join(work, "out")
            p = subprocess.run([args.tlqg, "plan", path, "--out", out], capture_output=True, text=True)
            plan_file = os.path.join(out, "plan.json")
            if p.returncode not in (0, 1) or not os.path.exists(plan_file):
                sys.exit(f"tlqg plan {path} failed (exit {p.returncode}):\n{p.stderr.strip()}")
            with open(plan_file) as f:
                plan = json.load(f)
            shutil.rmtree(out, ignore_errors=True)
            if best is None or plan["solve_time_s"] < best["solve_time_s"]:
                best = plan
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {
        "status": best["status"],
        "converged": best["converged"],
        "iterations": best["iterations"],
        "attempts": best["attempts"],
        "total_iterations": best["total_iterations"],
        "objective": best["objective"],
        "solve_time_s": best["solve_time_s"],
        "time_per_iteration_s": best["solve_time_s"] / max(1, best["total_iterations"]),
        "controls": best["controls"],
    }


def ipopt(args, sc):
    """tlqg_casadi.py's solve of one scenario: status, iterations, times,
    IPOPT's objective and the rollout's J of its controls."""
    opts = types.SimpleNamespace(max_iter=args.max_iter, max_wall_time=args.max_wall_time,
                                 verbose=False, repeat=args.repeat)
    try:
        sol, stats, t_solve, t_build = tc.solve(sc, opts)
    except RuntimeError as e:
        return {"status": f"error: {e}", "success": False, "iterations": None, "solve_time_s": None,
                "build_time_s": None, "J": None, "J_ipopt": None, "violation": None}
    u = tc.controls_of(sc, sol["x"])
    j, viol = rollout_j(sc, u)
    status = stats.get("return_status")
    return {"status": status, "success": status == "Solve_Succeeded", "iterations": stats.get("iter_count"),
            "solve_time_s": t_solve, "build_time_s": t_build, "J": j, "J_ipopt": float(sol["f"]),
            "violation": viol}


def rollout_j(sc, controls):
    """(J, largest constraint violation) of a control sequence by the numpy rollout."""
    with np.errstate(all="ignore"):
        try:
            ro = sm.rollout(sc, controls)
            v = sm.violations(sc, controls, ro)
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
            return None, None
    return (ro.objective if np.isfinite(ro.objective) else None), v["max"]


def short_status(s):
    return {"converged": "converged", "Solve_Succeeded": "converged"}.get(s, s)


def cell(t, iterations, status, ok):
    """`ms (iterations)`, with the status when the solver did not succeed."""
    if t is None:
        return f"- ({short_status(status)})"
    note = "" if ok else f", {short_status(status)}"
    return f"{1e3 * t:.1f} ({iterations}{note})"


def row(label, tl, ip):
    t_it = tl["time_per_iteration_s"]
    t_ip = ip["solve_time_s"]
    i_it = t_ip / ip["iterations"] if t_ip and ip["iterations"] else None
    tl_iters = (f"{tl['total_iterations']} in {tl['attempts']} starts" if tl["attempts"] > 1
                else f"{tl['iterations']}")
    dj = f"{abs(tl['objective'] / ip['J'] - 1):.1e}" if ip["J"] is not None else "-"
    per_it = "-" if i_it is None else f"{1e3 * i_it:.2f}"
    ratio_it = "-" if i_it is None else f"{i_it / t_it:.1f}x"
    ratio = "-" if t_ip is None else f"{t_ip / tl['solve_time_s']:.1f}x"
    facts = tl.get("ipm_factorizations")
    per_sqp = (f"{facts} ({facts / max(1, tl['total_iterations']):.1f})" if facts is not None else "-")
    return (f"| {label} | {cell(tl['solve_time_s'], tl_iters, tl['status'], tl['converged'])} "
            f"| {1e3 * t_it:.2f} | {per_sqp} | {cell(t_ip, ip['iterations'], ip['status'], ip['success'])} "
            f"| {per_it} | {ratio_it} | {ratio} | {dj} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--repeat", type=int, default=3, help="best of N solves per solver and row (default 3)")
    ap.add_argument("--tlqg-bench", metavar="PATH",
                    help="an already built nxsweep bench executable (default: cargo bench --profile regress)")
    ap.add_argument("--tlqg", metavar="PATH", default=default_tlqg(),
                    help="the tlqg CLI for the scenario files (default %(default)s)")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT max_iter (default 3000)")
    ap.add_argument("--max-wall-time", type=float, default=300.0,
                    help="IPOPT max_wall_time per solve in s (default 300)")
    ap.add_argument("--no-scenarios", action="store_true", help="only the point-mass rows")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's `nx-sweep` section")
    ap.add_argument("nx", nargs="*", type=int, default=[2, 4, 6, 8, 10, 12])
    args = ap.parse_args()
    if any(n not in (2, 4, 6, 8, 10, 12) for n in args.nx):
        ap.error("NX must be among 2 4 6 8 10 12")
    command = "python3 benches/peers/nxsweep.py " + " ".join(sys.argv[1:])
    load_before = os.getloadavg()[0]

    rows, notes = [], []
    for nx in args.nx:
        sc = point_mass(nx // 2)
        tl = tlqg_bench(args, nx)
        tl["J"], tl["violation"] = rollout_j(sc, tl["controls"])
        ip = ipopt(args, sc)
        rows.append(row(str(nx), tl, ip))
        notes.append(describe(f"nx = {nx}", tl, ip, extra=f", detour {tl['max_offset']:.3f}"))
        print(notes[-1], file=sys.stderr, flush=True)
    if not args.no_scenarios:
        for nx, path in SCENARIOS:
            sc = sm.load(os.path.join(ROOT, path))
            tl = tlqg_cli(args, os.path.join(ROOT, path))
            tl["J"], tl["violation"] = rollout_j(sc, tl["controls"])
            ip = ipopt(args, sc)
            name = os.path.basename(path)
            rows.append(row(f"{nx} ({name})", tl, ip))
            notes.append(describe(name, tl, ip))
            print(notes[-1], file=sys.stderr, flush=True)
    load_after = os.getloadavg()[0]

    table = ["| nx | tlqg total ms (iterations) | tlqg ms per iteration "
             "| tlqg KKT factorisations (per iteration) | IPOPT total ms (iterations) "
             "| IPOPT ms per iteration | per-iteration ratio | total ratio | \\|J_tlqg/J_IPOPT - 1\\| |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"] + rows
    print("\n".join(table))
    print()
    print("\n".join(notes))
    print(f"load average (1 min): {load_before:.1f} before, {load_after:.1f} after")
    if args.markdown:
        c = POINT_MASS
        problem = (
            f"The problem (benches/nxsweep.rs states it exactly): a damped point mass in D = 1..6 dimensions "
            f"(nx = 2D, nu = D; v' = v + dt (u - {c['damping']} v), p' = p + dt v', dt = {c['dt']}) sensing its "
            f"position with noise variance {c['base_var']} + {c['var_per_dist2']} |p - b|^2 (beacon b = (1, ..., 1)), "
            f"planned from rest at the origin to rest at ({c['goal_x']:g}, 0, ..., 0), K = {c['horizon']}"
            + ("; and the two quadrotor scenario files, tlqg by its CLI." if not args.no_scenarios else "."))
        method = (
            f"Best of {args.repeat} solve{'s' if args.repeat > 1 else ''} per solver and row, tlqg with default "
            "settings (its time and iterations over all its starts), IPOPT's time without building the "
            "expression graph; the ratios are IPOPT / tlqg, J_IPOPT is the numpy rollout of IPOPT's controls, "
            "and a solver that did not succeed has its status in its cells. tlqg's KKT factorisations are "
            "those of the reduced system over all its subproblems (IpmBackend::factorizations; an SQP "
            "iteration solves a whole convex subproblem, an IPOPT iteration factors its KKT system about "
            "once); the scenario files' rows, by the CLI, do not report them.")
        write_section(args.markdown, "nx-sweep", "\n".join(
            ["## State dimension: tlqg against CasADi + IPOPT", "", header(command), "", problem, "", method, ""]
            + table))


def describe(label, tl, ip, extra=""):
    """A console line: both solvers' statuses and objectives, and the
    transcription check (the rollout of tlqg's controls against tlqg's J)."""
    if tl["J"] is not None:
        check = f"{tl['J']:.10g} (relative difference {abs(tl['J'] - tl['objective']) / abs(tl['objective']):.1e})"
    else:
        check = "failed"
    ip_j = "-" if ip["J"] is None else f"{ip['J']:.10g}"
    ip_t = "" if ip["build_time_s"] is None else f", graph built in {ip['build_time_s']:.1f} s"
    viol = "-" if ip["violation"] is None else f"{ip['violation']:.1e}"
    return (f"{label}: tlqg {tl['status']} ({tl['iterations']} iterations, {tl['attempts']} start(s), "
            f"{tl['total_iterations']} in all), J = {tl['objective']:.10g}, rollout of its controls "
            f"{check}{extra}; IPOPT {ip['status']} ({ip['iterations']} iterations{ip_t}), "
            f"J by rollout {ip_j}, violation {viol}")


if __name__ == "__main__":
    main()
