#!/usr/bin/env python3
"""Side-by-side timing of tlqg and CasADi + IPOPT on paper-car, on this machine.

Runs `cargo bench --bench sweep` (tlqg, best of --repeat solves per K, with
the default interior-point subproblem backend and with Clarabel) and
`tlqg_casadi.py` (CasADi + IPOPT, best of --repeat solves per K) for each K,
then prints a Markdown table with iterations, objectives, solve times and the
speed-up (IPOPT time / tlqg time).

Each K is timed in rounds: one round solves it with tlqg (both backends)
and then with IPOPT, back to back, so that the two see the same machine
(on a shared virtual machine the speed drifts by 20% or more over minutes).
With --rounds R > 1 the table gives the median of the R rounds' times and
speed-ups, and the range of the speed-ups.

With --markdown FILE the table (headed by the machine, the date and the
command) replaces the `paper-car` section of FILE (docs/benchmarks.md);
with --readme FILE a short form replaces its `results-paper-car` section.

Usage: python3 benches/peers/compare.py [--repeat 3] [--rounds 1]
           [--markdown docs/benchmarks.md] [--readme README.md] [K ...]
       (default K: 20 40 80 160 320)
"""

import argparse
import json
import os
import subprocess
import sys

from mdsection import header, machine, write_section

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
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--markdown", help="write the table into this file's `paper-car` section")
    ap.add_argument("--readme", help="write the short table into this file's `results-paper-car` section")
    ap.add_argument("K", nargs="*", type=int, default=[20, 40, 80, 160, 320])
    args = ap.parse_args()
    command = "python3 benches/peers/compare.py " + " ".join(sys.argv[1:])

    def sweep(backend, k):
        tl = subprocess.run(
            ["cargo", "bench", "--quiet", "--bench", "sweep", "--",
             "--repeat", str(args.repeat), "--backend", backend, str(k)],
            cwd=ROOT, check=True, capture_output=True, text=True,
        )
        return {r["K"]: r for r in json_lines(tl.stdout)}[k]

    def ipopt(k):
        p = subprocess.run(
            [sys.executable, os.path.join(HERE, "tlqg_casadi.py"), "--K", str(k), "--repeat", str(args.repeat)],
            check=True, capture_output=True, text=True,
        )
        return json_lines(p.stdout)[-1]

    # rounds[k] = [(tlqg, clarabel, ipopt), ...]
    rounds = {k: [] for k in args.K}
    for _ in range(args.rounds):
        for k in args.K:
            rounds[k].append((sweep("ipm", k), sweep("clarabel", k), ipopt(k)))

    def median(v):
        v = sorted(v)
        n = len(v)
        return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])

    lines = ["| K | tlqg iterations | tlqg J | tlqg time (s) | tlqg with Clarabel (s) "
             "| IPOPT iterations | IPOPT J | IPOPT time (s) | speed-up |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    short = ["| K | J (tlqg) | J (IPOPT) | iterations (tlqg / IPOPT) | tlqg (s) | IPOPT (s) | speed-up |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    notes = []
    for k in args.K:
        rs = rounds[k]
        a, c, b = rs[0]
        t_ours = median([r[0]["solve_time_s"] for r in rs])
        t_clar = median([r[1]["solve_time_s"] for r in rs])
        t_peer = median([r[2]["solve_time_s"] for r in rs])
        ratios = [r[2]["solve_time_s"] / r[0]["solve_time_s"] for r in rs]
        spread = f" ({min(ratios):.1f}-{max(ratios):.1f})" if len(rs) > 1 else ""
        lines.append(
            f"| {k} | {a['iterations']} | {a['objective']:.7f} | {t_ours:.4f} "
            f"| {t_clar:.4f} "
            f"| {b['iterations']} | {b['objective']:.7f} | {t_peer:.4f} "
            f"| {median(ratios):.1f}x{spread} |"
        )
        short.append(
            f"| {k} | {a['objective']:.7f} | {b['objective']:.7f} | {a['iterations']} / {b['iterations']} "
            f"| {t_ours:.4f} | {t_peer:.4f} | {median(ratios):.1f}x |"
        )
        notes.append(f"tlqg K={k}: {a['status']}, {1e3 * a['time_per_iteration_s']:.2f} ms per iteration "
                     f"(evaluation {a['evaluation_s']:.4f} s, subproblems {a['subproblem_s']:.4f} s)")
    print("\n".join(lines))
    print()
    print("\n".join(notes))
    rounds_note = (f"best of {args.repeat} solves per round, median of {args.rounds} rounds, "
                   "the speed-up's range over the rounds in brackets" if args.rounds > 1
                   else f"best of {args.repeat} solves")
    if args.markdown:
        write_section(args.markdown, "paper-car", "\n".join([
            header(command), "",
            f"Paper-car (dt = 4 / K), default guess, {rounds_note}; IPOPT's time excludes "
            "building the expression graph.", ""] + lines))
    if args.readme:
        write_section(args.readme, "results-paper-car", "\n".join(
            short + ["", f"(on {machine()}, by `{command}`; the date is in docs/benchmarks.md.)"]))


if __name__ == "__main__":
    main()
