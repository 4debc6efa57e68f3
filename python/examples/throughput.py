"""Plans per second: one thread, plan_many on every core, and the Ray sweep.

    python examples/throughput.py [--n 160] [--repeat 3] [--json FILE]

Plans the same ``--n`` paper-car variants (``ray_sweep.variants``) three
ways, each ``--repeat`` times (the median time counts):

* ``plan_many(threads=1)``: the single-thread baseline;
* ``plan_many(threads=C)`` with C the cores of this machine;
* ``ray_sweep.sweep`` on a local Ray with C CPUs (tasks of ``--batch-size``
  plans, one thread each), after a warm-up that starts the workers.

It checks that the three give the same objectives and controls, and
prints the throughputs, the speedups over one thread and Ray's overhead:
its start (``ray.init``), its cost per task (no-op tasks), and the sweep's
time against plan_many's on the same cores. Other work on the cores lowers
every speedup: the script prints how many cores other processes kept busy
just before each measurement, and ``--wait-quiet S`` waits up to S seconds
for them to go idle first.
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


def busy_seconds():
    """CPU seconds the whole machine has been busy (all cores; Linux
    /proc/stat), or None elsewhere."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()[1:]
    except OSError:
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def background_cores(seconds=2.0):
    """How many cores other processes keep busy, over ``seconds`` of this
    process sleeping (None where /proc/stat is missing)."""
    b0 = busy_seconds()
    time.sleep(seconds)
    b1 = busy_seconds()
    return None if b0 is None else (b1 - b0) / seconds


def wait_quiet(limit_s, threshold=0.25):
    """Waits up to ``limit_s`` for the other processes to use less than
    ``threshold`` cores; returns the last reading."""
    t0 = time.perf_counter()
    while True:
        bg = background_cores()
        if bg is None or bg < threshold or time.perf_counter() - t0 > limit_s:
            return bg


def timed(f, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=160, help="variants planned per measurement (default 160)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeat", type=int, default=3, help="measurements of each (median; default 3)")
    p.add_argument("--batch-size", type=int, default=8, help="plans per Ray task (default 8)")
    p.add_argument("--cores", type=int, default=os.cpu_count(), help="threads and Ray CPUs (default: all)")
    p.add_argument("--json", default=None, help="also write the numbers to this file")
    p.add_argument(
        "--wait-quiet",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for other processes to leave the cores idle before each measurement",
    )
    a = p.parse_args(argv)
    cores = a.cores
    load = os.getloadavg()
    print(f"tlqg {tlqg.__version__}; {a.n} paper-car variants; {cores} cores; load average {load[0]:.2f}")
    background = []

    def quiet():
        bg = wait_quiet(a.wait_quiet)
        if bg is not None:
            background.append(bg)

    scenarios = [tlqg.Scenario.from_dict(d) for d in variants(a.n, a.seed)]
    tlqg.plan_many(scenarios[: 2 * cores], threads=cores)  # warm-up

    # One thread and every core in turn, so that both see the same
    # background load.
    t1s, tcs = [], []
    for _ in range(a.repeat):
        quiet()
        t, _, ref = timed(lambda: tlqg.plan_many(scenarios, threads=1), 1)
        t1s.append(t)
        quiet()
        t, _, many = timed(lambda: tlqg.plan_many(scenarios, threads=cores), 1)
        tcs.append(t)
    t1, tc = statistics.median(t1s), statistics.median(tcs)
    for x, y in zip(ref, many):
        assert float(x.objective) == float(y.objective) and np.array_equal(x.controls, y.controls)
    solve_s = sum(x.solve_time for x in ref)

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
    trs = []
    for _ in range(a.repeat):
        quiet()
        t, _, r = timed(lambda: sweep(dicts, None, batch_size=a.batch_size, progress=False), 1)
        trs.append(t)
    tr = statistics.median(trs)
    table = r["table"]
    assert table.column("objective").to_pylist() == [float(x.objective) for x in ref]
    for x, row in zip(ref, table.column("controls").to_pylist()):
        assert np.array_equal(np.array(row), x.controls)
    ray.shutdown()
    load_end = os.getloadavg()

    n = a.n
    res = {
        "n": n,
        "cores": cores,
        "load_average_at_start": load[0],
        "load_average_at_end": load_end[0],
        "background_cores_before_each": background,
        "converged": sum(x.converged for x in ref),
        "mean_solve_time_s": solve_s / n,
        "single_thread": {"seconds": t1, "all": t1s, "plans_per_s": n / t1},
        "plan_many": {"threads": cores, "seconds": tc, "all": tcs, "plans_per_s": n / tc, "speedup": t1 / tc},
        "ray": {
            "batch_size": a.batch_size,
            "seconds": tr,
            "all": trs,
            "plans_per_s": n / tr,
            "speedup": t1 / tr,
            "init_s": t_init,
            "per_task_overhead_ms": 1e3 * per_task,
            "overhead_vs_plan_many": tr / tc - 1.0,
        },
    }
    print(
        f"converged {res['converged']}/{n}; mean solve time {1e3 * res['mean_solve_time_s']:.1f} ms; "
        f"load average at the end {load_end[0]:.2f}"
    )
    if background:
        print(
            "cores kept busy by other processes just before each measurement: "
            + ", ".join(f"{b:.2f}" for b in background)
        )
    print("| how | seconds (median) | plans/s | speedup over 1 thread |")
    print("|---|---:|---:|---:|")
    print(f"| plan_many, 1 thread | {t1:.2f} | {n / t1:.1f} | 1.00x |")
    print(f"| plan_many, {cores} threads | {tc:.2f} | {n / tc:.1f} | {t1 / tc:.2f}x |")
    print(f"| Ray, {cores} CPUs, {a.batch_size} plans/task | {tr:.2f} | {n / tr:.1f} | {t1 / tr:.2f}x |")
    print(
        f"Ray overhead: ray.init {t_init:.2f} s (once), {1e3 * per_task:.2f} ms per task, "
        f"sweep {100 * (tr / tc - 1):+.1f}% time against plan_many on the same {cores} cores"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
