#!/usr/bin/env python3
"""Side-by-side timing of tlqg and CasADi + IPOPT on paper-car, on this machine.

Runs `cargo bench --bench sweep` (tlqg, best of --repeat solves per K, with
the default interior-point subproblem backend and with Clarabel) and
`tlqg_casadi.py` (CasADi + IPOPT, best of --repeat solves per K) for each K,
then prints a Markdown table with iterations, objectives, solve times and the
speed-up (IPOPT time / tlqg time).

Usage: python3 benches/peers/compare.py [--repeat 3] [K ...]   (default K: 20 40 80 160 320)
"""

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def json_lines(text):
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("K", nargs="*", type=int, default=[20, 40, 80, 160, 320])
    args = ap.parse_args()
    ks = [str(k) for k in args.K]

    def sweep(backend):
        tl = subprocess.run(
            ["cargo", "bench", "--quiet", "--bench", "sweep", "--",
             "--repeat", str(args.repeat), "--backend", backend, *ks],
            cwd=ROOT, check=True, capture_output=True, text=True,
        )
        return {r["K"]: r for r in json_lines(tl.stdout)}

    ours = sweep("ipm")
    clar = sweep("clarabel")

    peer = {}
    for k in args.K:
        p = subprocess.run(
            [sys.executable, os.path.join(HERE, "tlqg_casadi.py"), "--K", str(k), "--repeat", str(args.repeat)],
            check=True, capture_output=True, text=True,
        )
        peer[k] = json_lines(p.stdout)[-1]

    print("| K | tlqg iterations | tlqg J | tlqg time (s) | tlqg with Clarabel (s) "
          "| IPOPT iterations | IPOPT J | IPOPT time (s) | speed-up |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for k in args.K:
        a, c, b = ours[k], clar[k], peer[k]
        print(
            f"| {k} | {a['iterations']} | {a['objective']:.7f} | {a['solve_time_s']:.4f} "
            f"| {c['solve_time_s']:.4f} "
            f"| {b['iterations']} | {b['objective']:.7f} | {b['solve_time_s']:.4f} "
            f"| {b['solve_time_s'] / a['solve_time_s']:.1f}x |"
        )
    print()
    for k in args.K:
        a = ours[k]
        print(f"tlqg K={k}: {a['status']}, {1e3 * a['time_per_iteration_s']:.2f} ms per iteration "
              f"(evaluation {a['evaluation_s']:.4f} s, subproblems {a['subproblem_s']:.4f} s)")


if __name__ == "__main__":
    main()
