"""Plans per second: one thread, plan_many on every core, and the Ray sweep.

    python examples/throughput.py [--n 480] [--repeat 3] [--json FILE]

Plans the same ``--n`` paper-car variants (``ray_sweep.variants``) three
ways, each ``--repeat`` times (the median time counts):

* ``plan_many(threads=1)``: the single-thread baseline;
* ``plan_many(threads=C)`` with C the cores of this machine;
* ``ray_sweep.sweep`` on a local Ray with C CPUs (tasks of ``--batch-size``
  plans, one thread each), after a warm-up that starts the workers.

It checks that the three give the same objectives and controls, and
prints the throughputs, the speedups over one thread and Ray's overhead:
its start (``ray.init``), its cost per task (no-op tasks), and the sweep's
time against plan_many's on the same cores.

Other work on the cores lowers every speedup. On Linux the script reads,
for each measurement, how many cores processes other than this one and its
children (the Ray workers) kept busy meanwhile, prints it, and measures
again (up to ``--tries`` times, after waiting up to ``--wait-quiet``
seconds for the cores to go idle) when that exceeds ``--max-background``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

import tlqg
from ray_sweep import sweep, variants


def machine_busy_s():
    """CPU seconds the whole machine has been busy (all cores, from
    /proc/stat), or None off Linux."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:9]]
    except OSError:
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def own_busy_s():
    """CPU seconds of this process and its living descendants (from /proc)."""
    procs = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        # Fields after the parenthesised command: state ppid ... utime stime cutime cstime.
        rest = stat[stat.rindex(")") + 2 :].split()
        procs[int(name)] = (int(rest[1]), sum(int(x) for x in rest[11:15]))
    children = {}
    for pid, (ppid, _) in procs.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0, [os.getpid()]
    while todo:
        pid = todo.pop()
        total += procs.get(pid, (0, 0))[1]
        todo.extend(children.get(pid, []))
    return total / os.sysconf("SC_CLK_TCK")


def measure(f, tries, max_background, wait_quiet):
    """(seconds, background cores during the run, result) of ``f()``, run
    again while other processes kept more than ``max_background`` cores busy."""
    best = None
    for attempt in range(tries):
        if attempt and wait_quiet > 0:
            waited = 0.0
            while waited < wait_quiet:
                m0 = machine_busy_s()
                time.sleep(2.0)
                waited += 2.0
                if (machine_busy_s() - m0) / 2.0 < max_background:
                    break
        m0 = machine_busy_s()
        o0 = own_busy_s() if m0 is not None else 0.0
        t0 = time.perf_counter()
        out = f()
        seconds = time.perf_counter() - t0
        if m0 is None:
            return seconds, None, out
        background = max(0.0, ((machine_busy_s() - m0) - (own_busy_s() - o0)) / seconds)
        if best is None or background < best[1]:
            best = (seconds, background, out)
        if background <= max_background:
            break
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=480, help="variants planned per measurement (default 480)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeat", type=int, default=3, help="measurements of each (median; default 3)")
    p.add_argument("--batch-size", type=int, default=4, help="plans per Ray task (default 4)")
    p.add_argument("--cores", type=int, default=os.cpu_count(), help="threads and Ray CPUs (default: all)")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    p.add_argument("--tries", type=int, default=4, help="runs of a measurement at most (default 4)")
    p.add_argument(
        "--max-background",
        type=float,
        default=0.1,
        help="cores other processes may keep busy during a measurement (default 0.1)",
    )
    p.add_argument(
        "--wait-quiet", type=float, default=60.0, help="seconds to wait for idle cores before a retry (default 60)"
    )
    p.add_argument("--markdown", help="write the table into this file's `python` section (docs/benchmarks.md)")
    p.add_argument("--readme", help="write one line into this file's `results-python` section (README.md)")
    a = p.parse_args(argv)
    cores = a.cores
    print(f"tlqg {tlqg.__version__}; {a.n} paper-car variants; {cores} cores; load average {os.getloadavg()[0]:.2f}")
    scenarios = [tlqg.Scenario.from_dict(d) for d in variants(a.n, a.seed)]
    tlqg.plan_many(scenarios[: 2 * cores], threads=cores)  # warm-up

    def run(f):
        return measure(f, a.tries, a.max_background, a.wait_quiet)

    # One thread and every core in turn, so that both see the same machine.
    one, many = [], []
    for _ in range(a.repeat):
        one.append(run(lambda: tlqg.plan_many(scenarios, threads=1)))
        many.append(run(lambda: tlqg.plan_many(scenarios, threads=cores)))
    ref = one[0][2]
    for x, y in zip(ref, many[0][2]):
        assert float(x.objective) == float(y.objective) and np.array_equal(x.controls, y.controls)

    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
    t_init = time.perf_counter() - t0
    dicts = [s.to_dict() for s in scenarios]
    # Warm-up: start every worker and import tlqg in it.
    sweep(dicts[: 2 * cores], None, batch_size=1, progress=False)
    noop = ray.remote(num_cpus=1)(lambda: None)
    ray.get([noop.remote() for _ in range(20)])
    n_noop = 400
    t0 = time.perf_counter()
    ray.get([noop.remote() for _ in range(n_noop)])
    per_task = (time.perf_counter() - t0) / n_noop
    rays = [run(lambda: sweep(dicts, None, batch_size=a.batch_size, progress=False)) for _ in range(a.repeat)]
    table = rays[0][2]["table"]
    assert table.column("objective").to_pylist() == [float(x.objective) for x in ref]
    for x, row in zip(ref, table.column("controls").to_pylist()):
        assert np.array_equal(np.array(row), x.controls)
    ray.shutdown()

    n = a.n
    t1, tc, tr = (statistics.median(m[0] for m in ms) for ms in (one, many, rays))

    def entry(ms, t):
        return {
            "seconds": t,
            "all": [m[0] for m in ms],
            "background_cores": [m[1] for m in ms],
            "plans_per_s": n / t,
            "speedup": t1 / t,
        }

    res = {
        "n": n,
        "cores": cores,
        "converged": sum(x.converged for x in ref),
        "mean_solve_time_s": sum(x.solve_time for x in ref) / n,
        "single_thread": entry(one, t1),
        "plan_many": {"threads": cores, **entry(many, tc)},
        "ray": {
            "batch_size": a.batch_size,
            **entry(rays, tr),
            "init_s": t_init,
            "per_task_overhead_ms": 1e3 * per_task,
            "overhead_vs_plan_many": tr / tc - 1.0,
        },
    }
    print(f"converged {res['converged']}/{n}; mean solve time {1e3 * res['mean_solve_time_s']:.1f} ms")
    print("| how | seconds (median) | plans/s | speedup over 1 thread | other processes' cores meanwhile |")
    print("|---|---:|---:|---:|---|")
    for name, key in (
        ("plan_many, 1 thread", "single_thread"),
        (f"plan_many, {cores} threads", "plan_many"),
        (f"Ray, {cores} CPUs, {a.batch_size} plans/task", "ray"),
    ):
        e = res[key]
        bg = ", ".join("?" if b is None else f"{b:.2f}" for b in e["background_cores"])
        print(f"| {name} | {e['seconds']:.2f} | {e['plans_per_s']:.1f} | {e['speedup']:.2f}x | {bg} |")
    print(
        f"Ray overhead: ray.init {t_init:.2f} s (once), {1e3 * per_task:.2f} ms per task, "
        f"sweep {100 * (tr / tc - 1):+.1f}% time against plan_many on the same {cores} cores"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    if a.markdown or a.readme:
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        sys.path.insert(0, os.path.join(root, "benches", "peers"))
        from mdsection import header, write_section

        command = "python python/examples/throughput.py " + " ".join(argv if argv is not None else sys.argv[1:])
        rows = ["| how | seconds (median) | plans/s | speedup over 1 thread |", "|---|---:|---:|---:|"]
        for name, key in (
            ("plan_many, 1 thread", "single_thread"),
            (f"plan_many, {cores} threads", "plan_many"),
            (f"Ray, {cores} CPUs, {a.batch_size} plans/task", "ray"),
        ):
            e = res[key]
            rows.append(f"| {name} | {e['seconds']:.2f} | {e['plans_per_s']:.1f} | {e['speedup']:.2f}x |")
        ov = (
            f"Ray's overhead: `ray.init` {t_init:.2f} s once, {1e3 * per_task:.2f} ms per task, "
            f"{100 * (tr / tc - 1):+.1f}% time against `plan_many` on the same {cores} cores."
        )
        body = [header(command), "", f"{n} paper-car variants (`ray_sweep.variants`), "
                f"{res['converged']} converged, mean solve {1e3 * res['mean_solve_time_s']:.0f} ms.", ""] + rows + ["", ov]
        if a.markdown:
            write_section(a.markdown, "python", "\n".join(body))
        if a.readme:
            short = (f"Batch planning from Python (`python python/examples/throughput.py`, {n} paper-car variants): "
                     f"{res['single_thread']['plans_per_s']:.1f} plans/s on one thread, "
                     f"{res['plan_many']['plans_per_s']:.1f} with `plan_many` on {cores} "
                     f"({res['plan_many']['speedup']:.2f}x), {res['ray']['plans_per_s']:.1f} on Ray "
                     f"({res['ray']['speedup']:.2f}x).")
            write_section(a.readme, "results-python", short)
    return 0


if __name__ == "__main__":
    sys.exit(main())
