#!/usr/bin/env python3
"""Seeded generator of the tlqg scenario corpus (issue 23, item 3).

Writes scenario files of the project's format (docs/scenario.md) into
--out (default benches/corpus/scenarios), deterministically from --seed
(numpy's default_rng seeded with [seed, family, index, attempt]). Two
families:

* pc-NNN: paper-car-like (--paper of them, default 80): unicycle, dt = 0.1,
  K from 30 to 60, one to three range-bearing landmarks, zero to two keep-out
  zones near the start-goal segment (half of them across it), r_u = 1.5,
  W_u = 0.02 I, r_g = 0.1; eps = 1 for half of them, else log-uniform in
  [0.1, 2].
* gNNN-MODEL-SENSOR-zZ: general (--count minus --paper): unicycle, bicycle,
  point and double integrator in turn; range-bearing, position or stacked
  (both) sensors; 0 to 3 keep-out zones (about half of them across the
  straight start-goal segment), some with a margin; some goals with a margin;
  eps log-uniform in [0.1, 2]; K from 20 to 80; dt from 0.08 to 0.12.

Every goal is at most half of the model's reach (K dt r_u; for the double
integrator, which must stop at the goal, r_u (K dt)^2 / 4) and at least
0.4 m away; no zone (with its margin) comes within 0.1 m of the goal ball or
of the start. Each file is checked with `tlqg check FILE` (the parser and the
model's derivative checks); a file it rejects (exit code 2) is drawn again with
the next attempt number, so the corpus depends only on the seed and the
parser. A file it reads but whose finite-difference checks disagree along
its probe rollout (exit code 1) is kept, with a header line saying so. Each file's header comment gives the command that made it.

Usage:
    python3 benches/corpus/generate.py [--seed 23] [--count 250] [--paper 80]
        [--out benches/corpus/scenarios] [--tlqg PATH]

--tlqg defaults to $CARGO_TARGET_DIR/release/tlqg, else target/release/tlqg.
Existing *.toml files in --out are removed first.
"""

import argparse
import glob
import math
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

MODELS = ["unicycle", "bicycle", "point", "double_integrator"]
SENSORS = ["rb", "pos", "both"]
FAMILY_PAPER, FAMILY_GENERAL = 1, 2


def default_tlqg():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "release", "tlqg")


def r3(v):
    return round(float(v), 3)


def sig(v, n=3):
    """v rounded to n significant digits."""
    v = float(v)
    if v == 0:
        return 0.0
    return round(v, n - 1 - int(math.floor(math.log10(abs(v)))))


def loguniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def fmt(v):
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    s = repr(float(v))
    return s


def along(s, g, lam, off):
    """The point at fraction lam of the segment s -> g, offset off to its left."""
    d = g - s
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    return s + lam * d + off * n


def seg_dist(o, a, b):
    d = b - a
    lam = np.clip(np.dot(o - a, d) / np.dot(d, d), 0.0, 1.0)
    return float(np.linalg.norm(a + lam * d - o))


def draw_zones(rng, s, g, n, r_g, size, across_p, near_only, rad_lo=0.1, rad_hi=0.3, margin_p=0.3):
    """n zones, each clear of the start and of the goal ball (rounded values
    checked); about across_p of them across the straight segment. Returns
    (zones, n_across) or None if no placement was found."""
    D = float(np.linalg.norm(g - s))
    zones = []
    n_across = 0
    for _ in range(n):
        for _try in range(200):
            r = sig(rng.uniform(rad_lo, rad_hi) * D * size)
            across = rng.uniform() < across_p
            if across:
                c = along(s, g, rng.uniform(0.25, 0.75), rng.uniform(-0.8, 0.8) * r)
            elif near_only:
                side = rng.choice([-1.0, 1.0])
                c = along(s, g, rng.uniform(0.1, 0.9), side * rng.uniform(1.1, 2.0) * r)
            else:
                c = along(s, g, rng.uniform(-0.3, 1.3), rng.uniform(-1.0, 1.0) * D)
            c = np.array([r3(c[0]), r3(c[1])])
            m = sig(rng.uniform(0.05, 0.25) * r) if rng.uniform() < margin_p else 0.0
            clear = 0.1
            if np.linalg.norm(c - s) < r + m + clear:
                continue
            if np.linalg.norm(c - g) < r + m + r_g + clear:
                continue
            if across and seg_dist(c, s, g) >= r:
                continue  # rounding moved it off the segment
            zones.append((c, r, m, across))
            n_across += across
            break
        else:
            return None
    return zones, n_across


def landmark(rng, s, g):
    D = float(np.linalg.norm(g - s))
    for _ in range(100):
        side = rng.choice([-1.0, 1.0])
        p = along(s, g, rng.uniform(-0.3, 1.3), side * rng.uniform(0.2, 1.0) * D)
        p = np.array([r3(p[0]), r3(p[1])])
        if min(np.linalg.norm(p - s), np.linalg.norm(p - g)) > 0.1:
            return p
    return p


def paper_case(rng):
    K = int(rng.integers(30, 61))
    dt = 0.1
    r_u = 1.5
    reach = K * dt * r_u
    D = rng.uniform(1.5, min(3.0, 0.5 * reach))
    phi = rng.uniform(-math.pi, math.pi)
    s = np.array([r3(rng.uniform(-2, 2)), r3(rng.uniform(-2, 2))])
    g = s + D * np.array([math.cos(phi), math.sin(phi)])
    g = np.array([r3(g[0]), r3(g[1])])
    th0 = 0.0 if rng.uniform() < 0.5 else r3(rng.uniform(-0.5, 0.5))
    thg = th0 if rng.uniform() < 0.5 else r3(th0 + rng.uniform(-0.5, 0.5))
    eps = 1.0 if rng.uniform() < 0.5 else sig(loguniform(rng, 0.1, 2.0))
    nz = int(rng.integers(0, 3))
    z = draw_zones(rng, s, g, nz, 0.1, 1.0, 0.5, True, rad_lo=0.1, rad_hi=0.25, margin_p=0.0)
    if z is None:
        return None
    zones, n_across = z
    lms = [landmark(rng, s, g) for _ in range(int(rng.integers(1, 4)))]
    sc = {
        "model": {"kind": "unicycle", "dt": dt},
        "noise": {"eps": eps, "initial_cov": [0.01] * 3, "process_cov": [0.01] * 3},
        "sensors": [{"kind": "range_bearing", "landmarks": [list(map(float, p)) for p in lms],
                     "base_var": 0.01, "var_per_dist2": 0.1}],
        "task": {"start": [float(s[0]), float(s[1]), th0], "goal": [float(g[0]), float(g[1]), thg],
                 "goal_radius": 0.1, "horizon": K, "control_radius": r_u, "control_weight": [0.02, 0.02]},
        "keep_out": zones,
    }
    what = (f"paper-car-like: unicycle, K = {K}, dt = 0.1, eps = {eps}, {len(lms)} range-bearing "
            f"landmark(s), {nz} zone(s) ({n_across} across the start-goal segment)")
    return sc, what


def general_case(rng, model, sensor):
    K = int(rng.integers(20, 81))
    dt = r3(rng.uniform(0.08, 0.12))
    r_u = sig(rng.uniform(1.0, 2.0))
    T = K * dt
    reach = 0.25 * r_u * T * T if model == "double_integrator" else T * r_u
    D = rng.uniform(min(0.4, 0.3 * reach), min(4.0, 0.5 * reach))
    phi = rng.uniform(-math.pi, math.pi)
    s = np.array([r3(rng.uniform(-2, 2)), r3(rng.uniform(-2, 2))])
    g = s + D * np.array([math.cos(phi), math.sin(phi)])
    g = np.array([r3(g[0]), r3(g[1])])
    r_g = sig(rng.uniform(0.08, 0.25))
    g_margin = sig(rng.uniform(0.05, 0.3) * r_g) if rng.uniform() < 0.25 else 0.0
    eps = sig(loguniform(rng, 0.1, 2.0))
    if model == "unicycle":
        th0 = r3(phi + rng.uniform(-1.5, 1.5))
        start = [s[0], s[1], th0]
        goal = [g[0], g[1], r3(th0 + rng.uniform(-0.8, 0.8))]
    elif model == "bicycle":
        start = [s[0], s[1], r3(phi + rng.normal(0, 0.3)), 0.0]
        goal = [g[0], g[1], r3(phi + rng.normal(0, 0.3)), 0.0]
    elif model == "point":
        start, goal = [s[0], s[1]], [g[0], g[1]]
    else:
        v0 = (rng.uniform(0, 0.3) * np.array([math.cos(phi), math.sin(phi)])
              if rng.uniform() < 0.3 else np.zeros(2))
        start = [s[0], s[1], r3(v0[0]), r3(v0[1])]
        goal = [g[0], g[1], 0.0, 0.0]
    nx = len(start)
    nzones = int(rng.integers(0, 4))
    z = draw_zones(rng, s, g, nzones, r_g, 1.0, 0.5, False)
    if z is None:
        return None
    zones, n_across = z
    sensors = []
    if sensor in ("rb", "both"):
        nl = int(rng.integers(1, 4 if sensor == "rb" else 3))
        sensors.append({"kind": "range_bearing",
                        "landmarks": [list(map(float, landmark(rng, s, g))) for _ in range(nl)],
                        "base_var": sig(loguniform(rng, 0.005, 0.02)),
                        "var_per_dist2": sig(rng.uniform(0.05, 0.2))})
    if sensor in ("pos", "both"):
        sensors.append({"kind": "position", "light": list(map(float, landmark(rng, s, g))),
                        "base_var": sig(loguniform(rng, 0.005, 0.05)),
                        "var_per_dist2": sig(rng.uniform(0.05, 0.5))})
    m = {"kind": model, "dt": dt}
    if model == "bicycle":
        m["wheelbase"] = sig(rng.uniform(0.3, 0.6))
    task = {"start": [float(v) for v in start], "goal": [float(v) for v in goal], "goal_radius": r_g}
    if g_margin > 0:
        task["goal_margin"] = g_margin
    task.update({"horizon": K, "control_radius": r_u,
                 "control_weight": [sig(loguniform(rng, 0.01, 0.05)) for _ in range(2)]})
    sc = {
        "model": m,
        "noise": {"eps": eps, "initial_cov": [sig(loguniform(rng, 0.005, 0.02)) for _ in range(nx)],
                  "process_cov": [sig(loguniform(rng, 0.005, 0.02)) for _ in range(nx)]},
        "sensors": sensors,
        "task": task,
        "keep_out": zones,
    }
    sname = {"rb": "range-bearing", "pos": "position", "both": "stacked range-bearing + position"}[sensor]
    what = (f"general: {model}, K = {K}, dt = {dt}, eps = {eps}, {sname} sensor(s), "
            f"{nzones} zone(s) ({n_across} across the start-goal segment)"
            + (f", goal margin {g_margin}" if g_margin else ""))
    return sc, what


def toml_text(name, sc, header):
    out = [f"# {h}" for h in header]
    out.append(f'name = "{name}"')
    out.append("")
    out.append("[model]")
    for k, v in sc["model"].items():
        out.append(f"{k} = {fmt(v) if k != 'kind' else chr(34) + v + chr(34)}")
    out.append("")
    out.append("[noise]")
    for k, v in sc["noise"].items():
        out.append(f"{k} = {fmt(v)}")
    for s in sc["sensors"]:
        out.append("")
        out.append("[[sensors]]")
        out.append(f'kind = "{s["kind"]}"')
        for k in ("landmarks", "light", "base_var", "var_per_dist2"):
            if k in s:
                out.append(f"{k} = {fmt(s[k])}")
    out.append("")
    out.append("[task]")
    for k, v in sc["task"].items():
        out.append(f"{k} = {fmt(v)}")
    for c, r, m, _ in sc["keep_out"]:
        out.append("")
        out.append("[[keep_out]]")
        out.append(f"center = {fmt([float(c[0]), float(c[1])])}")
        out.append(f"radius = {fmt(r)}")
        if m > 0:
            out.append(f"margin = {fmt(m)}")
    return "\n".join(out) + "\n"


def check(tlqg, path):
    """`tlqg check FILE`: (accepted, derivatives agree, message). Exit code 2
    is a file the CLI rejects; 1 a file it reads whose finite-difference
    checks disagree somewhere along its probe rollout (a constant control
    from the start, which for a bicycle can steer through tan's pole at
    delta = pi/2, or pass a landmark): a valid problem, kept."""
    p = subprocess.run([tlqg, "check", path], capture_output=True, text=True)
    fails = [l.rsplit(None, 2)[0].strip() for l in p.stdout.splitlines() if l.endswith("FAIL")]
    return p.returncode in (0, 1), p.returncode == 0, (p.stderr.strip() or "; ".join(fails))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--count", type=int, default=250, help="number of files in all (default 250)")
    ap.add_argument("--paper", type=int, default=80, help="how many of them are paper-car-like (default 80)")
    ap.add_argument("--out", default=os.path.join(HERE, "scenarios"))
    ap.add_argument("--tlqg", default=default_tlqg(), help="the tlqg binary that checks each file")
    args = ap.parse_args()
    if not os.access(args.tlqg, os.X_OK):
        sys.exit(f"no tlqg binary at {args.tlqg} (build it: cargo build --release, or pass --tlqg)")
    if args.paper > args.count:
        sys.exit("--paper must not exceed --count")
    os.makedirs(args.out, exist_ok=True)
    for f in glob.glob(os.path.join(args.out, "*.toml")):
        os.remove(f)
    command = (f"python3 benches/corpus/generate.py --seed {args.seed} --count {args.count} "
               f"--paper {args.paper}")
    rejected = disagree = 0
    n_general = args.count - args.paper
    jobs = [(FAMILY_PAPER, i) for i in range(args.paper)] + [(FAMILY_GENERAL, i) for i in range(n_general)]
    for family, i in jobs:
        if family == FAMILY_GENERAL:
            model = MODELS[i % len(MODELS)]
            sensor = SENSORS[(i // len(MODELS)) % len(SENSORS)]
        for attempt in range(100):
            rng = np.random.default_rng([args.seed, family, i, attempt])
            made = paper_case(rng) if family == FAMILY_PAPER else general_case(rng, model, sensor)
            if made is None:
                continue
            sc, what = made
            if family == FAMILY_PAPER:
                name = f"pc-{i:03d}"
            else:
                name = f"g{i:03d}-{model.replace('double_integrator', 'di')}-{sensor}-z{len(sc['keep_out'])}"
            header = [f"Generated by: {command}",
                      f"(case {name}, attempt {attempt}; the tlqg corpus, benches/corpus/README.md)",
                      what]
            path = os.path.join(args.out, name + ".toml")
            with open(path, "w") as f:
                f.write(toml_text(name, sc, header))
            ok, agree, why = check(args.tlqg, path)
            if ok:
                if not agree:
                    disagree += 1
                    with open(path) as f:
                        text = f.read()
                    with open(path, "w") as f:
                        f.write(f"# tlqg check: finite differences disagree along its probe rollout ({why})\n"
                                + text)
                break
            rejected += 1
            print(f"{name} attempt {attempt} rejected by tlqg check: {why}", file=sys.stderr)
            os.remove(path)
        else:
            sys.exit(f"case {family}/{i}: no accepted variant in 100 attempts")
    print(f"wrote {len(jobs)} scenario files to {os.path.relpath(args.out, ROOT)} "
          f"({rejected} drawn variants rejected by tlqg check and redrawn; {disagree} kept whose "
          f"finite-difference checks disagree along tlqg check's probe rollout)")


if __name__ == "__main__":
    main()
