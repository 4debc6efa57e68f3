#!/usr/bin/env python3
"""Peak memory per horizon K: each scenario file at each K in its own process.

For every scenario file (default: paper-car, the planar quadrotor and the
12-state quadrotor of scenarios/) and every K, plans a copy of the file with
`horizon = K`, `dt` scaled by K0 / K (the file's own K0 and dt: the same
total time) and `[solver] max_time_s = --max-time` (default 2; a solve
stopped by its time limit returns without retries), multistart off, with
the tlqg CLI (`tlqg plan FILE --out DIR`), and reads the process's peak
resident memory from the kernel (`os.wait4`). The solver allocates its
workspace before the first iteration and nothing per iteration (the sparse
patterns, factors and stage caches are sized once), so the first
iterations reach most of the solve's peak (a restoration phase or a retry
adds its own); --check-full K also plans each file at that K with its own
settings (to convergence or its limits, retries included) and prints both
peaks.

Prints per file and K: the peak (MB), the memory per added stage (KB: the
peak's growth from the previous K over the stages added), and the number of
unknowns of the SQP subproblem (the `--verbose` header "tlqg SQP: N
variables, M constraint rows").
With --markdown FILE the table replaces the `memory` section of FILE.

Usage: python3 benches/memory.py [--tlqg PATH] [--max-time 2] [--check-full K]
           [--markdown docs/benchmarks.md] [--k K ...] [FILE ...]
       (default K: 40 125 250 500 1000; --tlqg defaults to
        $CARGO_TARGET_DIR/regress/tlqg, else target/regress/tlqg:
        `cargo build --profile regress --bin tlqg`)
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(HERE, "peers"))
from mdsection import header, write_section  # noqa: E402

DEFAULT_FILES = ["scenarios/paper_car.toml", "scenarios/planar_quadrotor.toml",
                 "scenarios/quadrotor.toml"]


def default_tlqg():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "regress", "tlqg")


def at_horizon(text, k, max_time):
    """The scenario text with horizon k, dt scaled to the same total time,
    multistart off and the solver's time limit (None: the file's own)."""
    k0 = int(re.search(r"^horizon\s*=\s*(\d+)", text, re.M).group(1))
    dt0 = float(re.search(r"^dt\s*=\s*([0-9.eE+-]+)", text, re.M).group(1))
    text = re.sub(r"^horizon\s*=.*$", f"horizon = {k}", text, count=1, flags=re.M)
    text = re.sub(r"^dt\s*=.*$", f"dt = {dt0 * k0 / k!r}", text, count=1, flags=re.M)
    extra = ["multistart = false"]
    if max_time is not None:
        extra.append(f"max_time_s = {max_time!r}")
    if re.search(r"^\[solver\]", text, re.M):
        text = re.sub(r"^(max_time_s|multistart)\s*=.*$\n?", "", text, flags=re.M)
        text = re.sub(r"^\[solver\]\s*$", "[solver]\n" + "\n".join(extra), text, count=1,
                      flags=re.M)
    else:
        text += "\n[solver]\n" + "\n".join(extra) + "\n"
    return text


def plan(tlqg, text):
    """(peak RSS in KB, unknowns, the CLI's summary line) of planning `text`
    (the child reaped by os.wait4, so its own peak is read)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scenario.toml")
        with open(path, "w") as f:
            f.write(text)
        with open(os.path.join(tmp, "stdout"), "w+") as so, \
                open(os.path.join(tmp, "stderr"), "w+") as se:
            proc = subprocess.Popen([tlqg, "plan", path, "--out", os.path.join(tmp, "out"),
                                     "--verbose"], stdout=so, stderr=se)
            _, _, usage = os.wait4(proc.pid, 0)
            so.seek(0)
            se.seek(0)
            out, err = so.read(), se.read()
        m = re.search(r"tlqg SQP: (\d+) variables", err)
        summary = next((l for l in (out + err).splitlines() if ": " in l and "objective" in l), "")
        return usage.ru_maxrss, int(m.group(1)) if m else None, summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tlqg", default=default_tlqg())
    ap.add_argument("--max-time", type=float, default=2.0)
    ap.add_argument("--check-full", type=int)
    ap.add_argument("--markdown")
    ap.add_argument("--k", nargs="+", type=int, default=[40, 125, 250, 500, 1000])
    ap.add_argument("files", nargs="*", default=DEFAULT_FILES)
    args = ap.parse_args()
    command = "python3 benches/memory.py " + " ".join(sys.argv[1:])
    lines = ["| scenario | K | unknowns | SQP iterations | peak memory (MB) | per added stage (KB) |",
             "|---|---:|---:|---:|---:|---:|"]
    checks = []
    for rel in args.files:
        with open(os.path.join(ROOT, rel)) as f:
            text = f.read()
        prev = None
        for k in args.k:
            kb, n, summary = plan(args.tlqg, at_horizon(text, k, args.max_time))
            print(f"{rel} K = {k}: {kb / 1024:.1f} MB, {n} unknowns ({summary})", flush=True)
            m = re.search(r"(\d+) iterations", summary)
            per = "-" if prev is None else f"{(kb - prev[1]) / (k - prev[0]):.0f}"
            lines.append(f"| {os.path.basename(rel)} | {k} | {n} | {m.group(1) if m else '-'} "
                         f"| {kb / 1024:.1f} | {per} |")
            prev = (k, kb)
        if args.check_full:
            k = args.check_full
            short, _, _ = plan(args.tlqg, at_horizon(text, k, args.max_time))
            full, _, summary = plan(args.tlqg, at_horizon(text, k, None))
            line = (f"{os.path.basename(rel)} at K = {k}: {short / 1024:.1f} MB within "
                    f"{args.max_time:g} s, {full / 1024:.1f} MB for the whole solve "
                    f"({summary.strip()})")
            print(line, flush=True)
            checks.append(line)
    print("\n".join(lines))
    if args.markdown:
        body = [header(command), "",
                f"Each file at each K (dt scaled to the file's total time) in its own process, "
                f"a time limit of {args.max_time:g} s, multistart off; the peak resident memory of the "
                f"process (the CLI, the parsed scenario and the plan's outputs included), read "
                f"by os.wait4.", ""] + lines
        if checks:
            body += ["", "The time-limited solve against the whole solve with the file's own settings "
                     "(retries and restoration phases included):", ""]
            body += [f"- {c}" for c in checks]
        write_section(args.markdown, "memory", "\n".join(body))


if __name__ == "__main__":
    main()
