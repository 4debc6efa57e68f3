#!/usr/bin/env python3
"""Long horizons: paper-car (dt = 4 / K) at each K in its own process.

Runs `cargo bench --bench sweep -- --isolate --repeat R K...` and prints,
per K: iterations, objective, solve time, time per iteration and per
iteration and stage, the interior point's iterations, all the
factorisations of the reduced KKT system and the subproblem time per
factorisation and stage, and the process's peak resident memory. With
--markdown FILE the table replaces the `horizons` section of FILE.

Usage: python3 benches/horizons.py [--repeat 1] [--markdown docs/benchmarks.md] [K ...]
       (default K: 40 125 250 500 1000 2000)
"""

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(HERE, "peers"))
from mdsection import header, write_section  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--markdown")
    ap.add_argument("K", nargs="*", type=int, default=[40, 125, 250, 500, 1000, 2000])
    args = ap.parse_args()
    command = "python3 benches/horizons.py " + " ".join(sys.argv[1:])
    out = subprocess.run(
        ["cargo", "bench", "--quiet", "--bench", "sweep", "--", "--isolate", "--repeat",
         str(args.repeat)] + [str(k) for k in args.K],
        cwd=ROOT, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(l) for l in out.splitlines() if l.startswith("{")]
    lines = ["| K | status | iterations | J | solve (s) | per iteration (ms) "
             "| per iteration and stage (us) | interior-point iterations | factorisations "
             "| subproblem per factorisation and stage (us) | peak memory (MB) |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        k, per = r["K"], r["time_per_iteration_s"]
        mem, ipm = r.get("peak_rss_kb"), r.get("ipm_iterations")
        fac = r.get("ipm_factorizations")
        sub = f"{1e6 * r['subproblem_s'] / fac / k:.2f}" if fac else "-"
        mem_mb = f"{mem / 1024:.1f}" if mem else "-"
        lines.append(
            f"| {k} | {r['status']} | {r['iterations']} | {r['objective']:.7f} | {r['solve_time_s']:.3f} "
            f"| {1e3 * per:.2f} | {1e6 * per / k:.1f} | {ipm or '-'} | {fac or '-'} | {sub} "
            f"| {mem_mb} |")
    print("\n".join(lines))
    if args.markdown:
        write_section(args.markdown, "horizons", "\n".join([
            header(command), "",
            f"Paper-car with dt = 4 / K, each K in its own process (the peak memory is that K's "
            f"alone), best of {args.repeat}. The interior-point iterations are those that solved "
            f"the solve's subproblems (one factorisation each; the active-set step's Newton steps "
            f"where it solved one); the factorisations also count the active-set step's failed "
            f"attempts and the cold retries, so the subproblem time per factorisation and stage is "
            f"the KKT solve's cost (one factorisation, its solves and the residuals) per stage.",
            ""] + lines))


if __name__ == "__main__":
    main()
