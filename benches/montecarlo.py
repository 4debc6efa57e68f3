#!/usr/bin/env python3
"""Monte Carlo throughput of the closed loop, as a table.

Runs `cargo bench --bench montecarlo` (criterion: paper-car's plan executed
by the EKF and the LQR policy, 2,000 runs per sample, on one thread and on
all of them) and reads criterion's estimates (the median time of a sample)
to print runs per second. With --markdown FILE the table replaces the
`montecarlo` section of FILE (docs/benchmarks.md); with --readme FILE one
line replaces its `results-montecarlo` section.

Usage: python3 benches/montecarlo.py [--markdown docs/benchmarks.md] [--readme README.md]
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

RUNS = 2000  # runs per criterion sample (benches/montecarlo.rs)
GROUP = "monte_carlo_paper_car"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--markdown")
    ap.add_argument("--readme")
    args = ap.parse_args()
    command = "python3 benches/montecarlo.py " + " ".join(sys.argv[1:])
    subprocess.run(["cargo", "bench", "--quiet", "--bench", "montecarlo"], cwd=ROOT, check=True,
                   stdout=sys.stderr)
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    base = os.path.join(target, "criterion", GROUP)
    rows = []
    for name in sorted(os.listdir(base)):
        est = os.path.join(base, name, "new", "estimates.json")
        if not name.endswith("_threads") or not os.path.exists(est):
            continue
        with open(est) as f:
            median_ns = json.load(f)["median"]["point_estimate"]
        threads = int(name.split("_")[0])
        rows.append((threads, RUNS / (median_ns * 1e-9)))
    rows.sort()
    lines = ["| threads | closed-loop runs per second |", "|---:|---:|"]
    lines += [f"| {t} | {r:,.0f} |" for t, r in rows]
    print("\n".join(lines))
    if args.markdown:
        write_section(args.markdown, "montecarlo", "\n".join([
            header(command), "",
            f"Paper-car's plan (K = 40) executed by the EKF and the LQR policy, no replanning; "
            f"criterion's median over samples of {RUNS:,} runs.", ""] + lines))
    if args.readme and rows:
        t, r = rows[-1]
        one = rows[0][1]
        write_section(args.readme, "results-montecarlo",
                      f"Monte Carlo of the closed loop (EKF + LQR, paper-car): {one:,.0f} runs/s on one "
                      f"thread, {r:,.0f} runs/s on {t} (`python3 benches/montecarlo.py`).")


if __name__ == "__main__":
    main()
