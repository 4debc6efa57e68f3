#!/usr/bin/env python3
"""One corpus case up close: tlqg (default and multistart) against IPOPT's reference.

For a scenario file, plans it with the tlqg release CLI with default
settings and with `solver.multistart = true`, takes IPOPT's line from
benches/corpus/ipopt.jsonl, rolls every control sequence out with the numpy
model of scenario_model.py, and prints for each: status, iterations, J, the
largest constraint violation, and per keep-out zone the side the path passes
it on (left or right of the zone's centre, looking from the start towards
the goal, at the step of closest approach) and the least clearance
|p - o| - (rho + margin). With --verbose also tlqg's iteration table (on
stderr).

Usage:
    python3 benches/peers/case.py FILE [FILE ...] [--tlqg PATH]
        [--reference benches/corpus/ipopt.jsonl] [--verbose]
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import scenario_model as sm  # noqa: E402
from corpus import ROOT, default_tlqg, load_reference, plan_tlqg, rel  # noqa: E402


def sides(sc, states):
    """Per zone: (side, step of closest approach, least clearance)."""
    out = []
    d = sc.goal[:2] - sc.start[:2]
    for c, r, m in sc.zones:
        p = states[1:, :2]
        dist = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
        t = int(np.argmin(dist))
        v = p[t] - c
        cross = d[0] * v[1] - d[1] * v[0]
        out.append(("left" if cross > 0 else "right", t + 1, float(dist[t] - r - m)))
    return out


def describe(label, sc, status, iterations, controls):
    if controls is None:
        print(f"  {label}: {status}")
        return
    ro = sm.rollout(sc, controls)
    v = sm.violations(sc, controls, ro)
    z = ", ".join(f"zone {j}: {s} (closest at step {t}, clearance {c:+.3e})"
                  for j, (s, t, c) in enumerate(sides(sc, ro.states)))
    print(f"  {label}: {status} ({iterations} iterations), J = {ro.objective:.7f} "
          f"(trace {ro.trace:.7f}, effort {ro.effort:.7f}), violation {v['max']:.1e}"
          + (f"; {z}" if z else ""))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--tlqg", default=default_tlqg())
    ap.add_argument("--reference", default=os.path.join(ROOT, "benches", "corpus", "ipopt.jsonl"))
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    ref = load_reference(args.reference)
    work = tempfile.mkdtemp(prefix="tlqg-case-")
    for f in args.files:
        sc = sm.load(f)
        print(f"{rel(f)}: {sc.kind}, K = {sc.horizon}, eps = {sc.eps}, {len(sc.zones)} zone(s)")
        r = ref.get(rel(f))
        if r:
            describe("IPOPT    ", sc, r["status"], r["iterations"], r["controls"])
        for ms in (False, True):
            p = plan_tlqg(args.tlqg, f, work, ms)
            extra = f", {p['attempts']} starts, {p['total_iterations']} iterations in all" if ms else ""
            describe("tlqg multistart" if ms else "tlqg     ", sc, p["status"] + extra, p["iterations"],
                     p["controls"])
        if args.verbose:
            subprocess.run([args.tlqg, "plan", f, "--out", os.path.join(work, "verbose"), "--verbose"],
                           stdout=subprocess.DEVNULL)


if __name__ == "__main__":
    main()
