#!/usr/bin/env python3
"""tlqg against CasADi + IPOPT on the scenario corpus (issue 23, item 3).

Plans every corpus file (benches/corpus/scenarios/*.toml) with the tlqg
release CLI (`tlqg plan FILE --out DIR`, default settings), one process at a
time unless --jobs says otherwise, and takes IPOPT's reference lines from
benches/corpus/ipopt.jsonl (written by `tlqg_casadi.py --scenario`; rerun
with --rerun-ipopt). Both solvers' controls are re-evaluated by the
independent numpy rollout of scenario_model.py: objective J and the
constraint violations (goal ball against r_g - goal_margin, control ball,
keep-out zones against rho + margin), each to 1e-6.

A solver "converges" on a case when it says so (tlqg: status converged;
IPOPT: Solve_Succeeded) and its rolled-out plan violates no constraint by
more than 1e-6. The J ratio J_tlqg / J_IPOPT is taken over the cases where
both converge; the time ratio t_IPOPT / t_tlqg too, with each solver's own
solve time (tlqg's plan.json solve_time_s, IPOPT's t_wall_total; neither
includes reading the file or building the expression graph).

Prints the summary: converged rate of each solver; the distribution of
J_tlqg / J_IPOPT (quantiles; how many are <= 1 + 1e-6, worse by more than
1e-6, 1% and 10%); every case where either solver is worse than the other by
more than 1e-6, or where only one converges (file, both J, both statuses);
the median and quartiles of the time ratio; the run's times.

Usage:
    python3 benches/peers/corpus.py [--tlqg PATH] [--corpus DIR] [--only SUBSTRING ...]
        [--reference benches/corpus/ipopt.jsonl] [--rerun-ipopt] [--multistart]
        [--jobs 1] [--json OUT.json] [--markdown docs/benchmarks.md [--section corpus]] [--check]

--tlqg defaults to $CARGO_TARGET_DIR/release/tlqg, else target/release/tlqg
(build it with `cargo build --release`). --rerun-ipopt solves the selected
files with IPOPT again (about 10 minutes for the whole corpus) and rewrites
their lines in --reference. --multistart plans copies of the files with
`[solver] multistart = true`. --jobs N runs N tlqg processes at once (the
times then compete for the cores: keep 1 for timing). --json writes the
per-case results; --markdown writes the summary between the markers
`<!-- BEGIN corpus -->` and `<!-- END corpus -->` of that file (creating it
if needed; --section NAME uses the markers `<!-- BEGIN NAME -->` and
`<!-- END NAME -->` instead, added at the end if missing). --check exits 1 unless issue 23's goal holds: every case IPOPT
converges on converges in tlqg, J_tlqg <= J_IPOPT (1 + 1e-6) on at least 98%
of the cases, worse by more than 1% on none, median time ratio at least 10.
"""

import argparse
import concurrent.futures
import datetime
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import scenario_model as sm  # noqa: E402

FEAS_TOL = 1e-6
J_TOL = 1e-6


def default_tlqg():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "release", "tlqg")


def rel(path):
    a = os.path.abspath(path)
    return os.path.relpath(a, ROOT) if a.startswith(ROOT + os.sep) else path


def with_multistart(text):
    """The scenario text with solver.multistart = true."""
    lines = text.splitlines()
    for i, l in enumerate(lines):
        if l.strip() == "[solver]":
            lines = [x for x in lines if not x.strip().startswith("multistart")]
            lines.insert(i + 1, "multistart = true")
            return "\n".join(lines) + "\n"
    return text.rstrip("\n") + "\n\n[solver]\nmultistart = true\n"


def plan_tlqg(tlqg, path, work, multistart):
    """Runs `tlqg plan` on one file; returns plan.json's fields of interest."""
    name = os.path.splitext(os.path.basename(path))[0]
    out = os.path.join(work, name)
    src = path
    if multistart:
        src = os.path.join(work, name + ".toml")
        with open(path) as f:
            text = f.read()
        with open(src, "w") as f:
            f.write(with_multistart(text))
    t0 = time.perf_counter()
    p = subprocess.run([tlqg, "plan", src, "--out", out], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    res = {"exit": p.returncode, "wall_time_s": wall}
    plan_file = os.path.join(out, "plan.json")
    if p.returncode == 2 or not os.path.exists(plan_file):
        res.update(status="error: " + (p.stderr.strip() or p.stdout.strip()), converged=False,
                   objective=None, controls=None, iterations=None, total_iterations=None,
                   attempts=None, solve_time_s=None)
        return res
    with open(plan_file) as f:
        plan = json.load(f)
    res.update({k: plan.get(k) for k in ("status", "converged", "objective", "iterations",
                                         "total_iterations", "attempts", "solve_time_s", "controls")})
    shutil.rmtree(out, ignore_errors=True)
    return res


def evaluate(sc, controls):
    """Independent rollout: (J, violations) of a control sequence, or (None, None)."""
    if controls is None:
        return None, None
    try:
        with np.errstate(all="ignore"):
            ro = sm.rollout(sc, controls)
            v = sm.violations(sc, controls, ro)
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
        return None, None
    if not np.isfinite(ro.objective):
        return None, v
    return ro.objective, v


def load_reference(path):
    ref = {}
    if os.path.exists(path):
        with open(path) as f:
            for line in f:
                line = line.strip()
                if line:
                    d = json.loads(line)
                    ref[d["file"]] = d
    return ref


def rerun_ipopt(files, reference):
    """Solves `files` with the peer and rewrites their lines in `reference`."""
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as tmp:
        tmp_path = tmp.name
    try:
        cmd = [sys.executable, os.path.join(HERE, "tlqg_casadi.py"), "--jsonl", tmp_path, "--scenario"] + files
        subprocess.run(cmd, check=True)
        new = load_reference(tmp_path)
    finally:
        os.remove(tmp_path)
    ref = load_reference(reference)
    ref.update(new)
    os.makedirs(os.path.dirname(os.path.abspath(reference)), exist_ok=True)
    with open(reference, "w") as f:
        for k in sorted(ref):
            f.write(json.dumps(ref[k], separators=(",", ":")) + "\n")


def quantiles(v, qs=(0.0, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0)):
    if not v:
        return {}
    return {q: float(np.quantile(np.array(v), q)) for q in qs}


def machine():
    model, cores = "unknown CPU", os.cpu_count()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {cores} cores"


def fmt_j(v):
    return "-" if v is None else f"{v:.7g}"


def summarise(cases, run):
    """The summary as Markdown lines, and the numbers it states."""
    n = len(cases)
    t_conv = [c for c in cases if c["tlqg_ok"]]
    i_conv = [c for c in cases if c["ipopt_ok"]]
    both = [c for c in cases if c["tlqg_ok"] and c["ipopt_ok"]]
    ratios = [c["ratio"] for c in both]
    le = sum(r <= 1 + J_TOL for r in ratios)
    worse = sum(r > 1 + J_TOL for r in ratios)
    worse1 = sum(r > 1.01 for r in ratios)
    worse10 = sum(r > 1.10 for r in ratios)
    better = sum(r < 1 - J_TOL for r in ratios)
    times = [c["ipopt"]["solve_time_s"] / c["tlqg"]["solve_time_s"] for c in both
             if c["tlqg"]["solve_time_s"]]
    missed = [c for c in cases if c["ipopt_ok"] and not c["tlqg_ok"]]
    stats = {
        "cases": n, "tlqg_converged": len(t_conv), "ipopt_converged": len(i_conv), "both": len(both),
        "ratio_le": le, "ratio_worse": worse, "ratio_worse_1pct": worse1, "ratio_worse_10pct": worse10,
        "ratio_better": better, "ratio_quantiles": quantiles(ratios), "time_ratio_quantiles": quantiles(times),
        "ipopt_converged_tlqg_not": len(missed),
    }
    pct = lambda a, b: f"{100.0 * a / b:.1f}%" if b else "-"
    L = []
    L.append(f"| | tlqg | IPOPT |")
    L.append("|---|---:|---:|")
    L.append(f"| converged (status, and every constraint to 1e-6 by the rollout) | {len(t_conv)}/{n} ({pct(len(t_conv), n)}) "
             f"| {len(i_conv)}/{n} ({pct(len(i_conv), n)}) |")
    L.append(f"| converged where the other does not | {sum(not c['ipopt_ok'] for c in t_conv)} "
             f"| {len(missed)} |")
    ts = run["tlqg_solve_s"]
    L.append(f"| total solve time over the corpus (s) | {ts:.1f} | {run['ipopt_solve_s']:.1f} |")
    L.append(f"| wall time of the corpus run (s) | {run['tlqg_wall_s']:.1f} | "
             f"{run['ipopt_wall_s']:.1f} (expression graphs and solves) |")
    mt = [abs(c["tlqg"]["J"] - c["tlqg"]["J_reported"]) / abs(c["tlqg"]["J_reported"]) for c in cases
          if c["tlqg"]["J"] is not None and c["tlqg"]["J_reported"]]
    mi = [abs(c["ipopt"]["J"] - c["ipopt"]["J_ipopt"]) / abs(c["ipopt"]["J_ipopt"]) for c in i_conv
          if c["ipopt"]["J_ipopt"]]
    stats["rollout_vs_tlqg_max_rel"] = max(mt) if mt else None
    stats["rollout_vs_ipopt_max_rel"] = max(mi) if mi else None
    L.append("")
    L.append(f"Transcription check: the numpy rollout of tlqg's controls reproduces tlqg's reported objective "
             f"to {max(mt) if mt else float('nan'):.1e} relative (largest over {len(mt)} plans); of IPOPT's "
             f"controls, IPOPT's own objective to {max(mi) if mi else float('nan'):.1e} (over its {len(mi)} "
             f"converged cases; IPOPT's states and covariances are variables that meet the recursion only "
             f"to its tolerance).")
    L.append("")
    L.append(f"J_tlqg / J_IPOPT over the {len(both)} cases where both converge:")
    L.append("")
    L.append("| J ratio | cases |")
    L.append("|---|---:|")
    L.append(f"| <= 1 + 1e-6 (as good or better) | {le} ({pct(le, len(both))}) |")
    L.append(f"| < 1 - 1e-6 (tlqg better) | {better} ({pct(better, len(both))}) |")
    L.append(f"| > 1 + 1e-6 (tlqg worse) | {worse} ({pct(worse, len(both))}) |")
    L.append(f"| > 1.01 | {worse1} ({pct(worse1, len(both))}) |")
    L.append(f"| > 1.10 | {worse10} ({pct(worse10, len(both))}) |")
    q = stats["ratio_quantiles"]
    if q:
        L.append("")
        L.append("| quantile | min | 25% | 50% | 75% | 90% | 95% | max |")
        L.append("|---|---:|---:|---:|---:|---:|---:|---:|")
        L.append("| J_tlqg / J_IPOPT | " + " | ".join(f"{q[k]:.6f}" for k in sorted(q)) + " |")
        tq = stats["time_ratio_quantiles"]
        L.append("| t_IPOPT / t_tlqg | " + " | ".join(f"{tq[k]:.2f}" for k in sorted(tq)) + " |")
    diff = [c for c in both if abs(c["ratio"] - 1) > J_TOL]
    diff.sort(key=lambda c: -c["ratio"])
    one = [c for c in cases if c["tlqg_ok"] != c["ipopt_ok"]]
    none = [c for c in cases if not c["tlqg_ok"] and not c["ipopt_ok"]]
    L.append("")
    L.append(f"Cases where one solver is worse by more than 1e-6 ({len(diff)}), where only one converges "
             f"({len(one)}), or neither ({len(none)}); J by the rollout:")
    L.append("")
    L.append("| file | J_tlqg / J_IPOPT | J tlqg | J IPOPT | tlqg status (iterations) | IPOPT status (iterations) |")
    L.append("|---|---:|---:|---:|---|---|")
    for c in diff + one + none:
        t, i = c["tlqg"], c["ipopt"]
        r = f"{c['ratio']:.6f}" if c["ratio"] is not None else "-"
        ts_ = t["status"] if t["status"] is None or len(t["status"]) < 90 else t["status"][:87] + "..."
        if not c["tlqg_ok"] and t.get("converged"):
            ts_ += f" (violation {t['violation']['max']:.1e})"
        is_ = i["status"]
        if not c["ipopt_ok"] and i.get("success"):
            is_ += f" (violation {i['violation']['max']:.1e})"
        L.append(f"| {c['file']} | {r} | {fmt_j(t['J'])} | {fmt_j(i['J'])} | "
                 f"{ts_} ({t['iterations']}) | {is_} ({i['iterations']}) |")
    return L, stats


def write_markdown(path, lines, section):
    BEGIN, END = f"<!-- BEGIN {section} -->", f"<!-- END {section} -->"
    if os.path.exists(path):
        with open(path) as f:
            text = f.read()
    else:
        text = f"# Benchmarks\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text or END not in text:
        text = text.rstrip("\n") + f"\n\n{BEGIN}\n{END}\n"
    a = text.index(BEGIN) + len(BEGIN)
    b = text.index(END)
    text = text[:a] + "\n" + "\n".join(lines) + "\n" + text[b:]
    with open(path, "w") as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--tlqg", default=default_tlqg())
    ap.add_argument("--corpus", default=os.path.join(ROOT, "benches", "corpus", "scenarios"))
    ap.add_argument("--only", nargs="+", metavar="SUBSTRING", help="only files whose name contains one of these")
    ap.add_argument("--reference", default=os.path.join(ROOT, "benches", "corpus", "ipopt.jsonl"))
    ap.add_argument("--rerun-ipopt", action="store_true")
    ap.add_argument("--multistart", action="store_true")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", metavar="OUT")
    ap.add_argument("--markdown", metavar="FILE")
    ap.add_argument("--section", default="corpus", help="marker name for --markdown (default corpus)")
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    command = "python3 " + " ".join([rel(sys.argv[0])] + sys.argv[1:])

    files = sorted(glob.glob(os.path.join(args.corpus, "*.toml")))
    if args.only:
        files = [f for f in files if any(s in os.path.basename(f) for s in args.only)]
    if not files:
        sys.exit(f"no scenario files in {args.corpus}")
    if not os.access(args.tlqg, os.X_OK):
        sys.exit(f"no tlqg binary at {args.tlqg} (cargo build --release, or pass --tlqg)")

    t0 = time.perf_counter()
    if args.rerun_ipopt:
        rerun_ipopt([rel(f) for f in files], args.reference)
    ipopt_wall = time.perf_counter() - t0
    ref = load_reference(args.reference)
    missing = [rel(f) for f in files if rel(f) not in ref]
    if missing:
        sys.exit(f"{len(missing)} file(s) have no IPOPT reference line in {rel(args.reference)} "
                 f"(first: {missing[0]}): run with --rerun-ipopt")
    if not args.rerun_ipopt:
        ipopt_wall = sum((ref[rel(f)].get("build_time_s") or 0) + (ref[rel(f)].get("solve_time_s") or 0)
                         for f in files)

    work = tempfile.mkdtemp(prefix="tlqg-corpus-")
    load_before = os.getloadavg()[0]
    t1 = time.perf_counter()
    try:
        with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            futs = [ex.submit(plan_tlqg, args.tlqg, f, work, args.multistart) for f in files]
            plans = []
            for k, fut in enumerate(futs):
                plans.append(fut.result())
                p = plans[-1]
                print(f"[{k + 1}/{len(files)}] {rel(files[k])}: tlqg {p['status']} "
                      f"({p['iterations']} iterations, {p['solve_time_s'] or 0:.3f} s)", file=sys.stderr)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    tlqg_wall = time.perf_counter() - t1
    load_after = os.getloadavg()[0]

    cases = []
    for f, p in zip(files, plans):
        sc = sm.load(f)
        r = ref[rel(f)]
        jt, vt = evaluate(sc, p["controls"])
        ji, vi = evaluate(sc, r["controls"])
        t_ok = bool(p["converged"]) and vt is not None and jt is not None and vt["max"] <= FEAS_TOL
        i_ok = bool(r["success"]) and vi is not None and ji is not None and vi["max"] <= FEAS_TOL
        ratio = jt / ji if (jt is not None and ji is not None and ji > 0) else None
        cases.append({
            "file": rel(f), "model": sc.kind, "K": sc.horizon, "eps": sc.eps, "zones": len(sc.zones),
            "sensors": [s.kind for s in sc.sensors],
            "tlqg": {"status": p["status"], "converged": p["converged"], "J": jt,
                     "J_reported": p["objective"], "violation": vt, "iterations": p["iterations"],
                     "total_iterations": p["total_iterations"], "attempts": p["attempts"],
                     "solve_time_s": p["solve_time_s"], "wall_time_s": p["wall_time_s"], "exit": p["exit"],
                     "controls": p["controls"]},
            "ipopt": {"status": r["status"], "success": r["success"], "J": ji, "J_ipopt": r.get("J_ipopt"),
                      "violation": vi, "iterations": r["iterations"], "solve_time_s": r["solve_time_s"],
                      "build_time_s": r.get("build_time_s")},
            "tlqg_ok": t_ok, "ipopt_ok": i_ok, "ratio": ratio,
        })

    run = {"load_before": load_before, "load_after": load_after, "tlqg_solve_s": sum(c["tlqg"]["solve_time_s"] or 0 for c in cases), "tlqg_wall_s": tlqg_wall,
           "ipopt_solve_s": sum(c["ipopt"]["solve_time_s"] or 0 for c in cases), "ipopt_wall_s": ipopt_wall}
    loads = [ref[rel(f)].get("load_average") for f in files]
    loads = [v for v in loads if v is not None]
    ipopt_load = (f"median {np.median(loads):.1f} over the IPOPT solves" if loads
                  else "not recorded for the IPOPT solves")
    lines, stats = summarise(cases, run)
    title = "Corpus: tlqg against CasADi + IPOPT" + (" (tlqg with multistart)" if args.multistart else "")
    head = [f"## {title}", "",
            f"{len(cases)} scenario files of benches/corpus/scenarios (generated by benches/corpus/generate.py; "
            f"IPOPT reference lines in {rel(args.reference)}{', rerun now' if args.rerun_ipopt else ''}), "
            f"tlqg with default settings{' and solver.multistart = true' if args.multistart else ''}"
            f"{f', {args.jobs} processes at once' if args.jobs > 1 else ', one process at a time'}. "
            f"Machine: {machine()}, load average (1 min) {load_before:.1f} before the tlqg runs and "
            f"{load_after:.1f} after, {ipopt_load}. "
            f"Date: {datetime.date.today().isoformat()}. "
            f"Command: `{command}`.",
            ""]
    print("\n".join(head + lines))
    if args.markdown:
        write_markdown(args.markdown, head + lines, args.section)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": command, "machine": machine(), "date": datetime.date.today().isoformat(),
                       "summary": stats, "run": run, "cases": cases}, f, indent=1)
    if args.check:
        ok = (stats["ipopt_converged_tlqg_not"] == 0 and stats["ratio_worse_1pct"] == 0
              and stats["both"] > 0 and stats["ratio_le"] >= 0.98 * stats["both"]
              and stats["time_ratio_quantiles"].get(0.5, 0) >= 10)
        print(f"issue 23 goal: {'met' if ok else 'NOT met'}")
        sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
