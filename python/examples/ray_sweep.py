"""Plan N scenario variants on Ray and write them as a Parquet dataset.

The variants are paper-car (the paper's unicycle among landmarks) with
random starts, goals, landmarks, keep-out zones and noise, drawn from a
seed, every one valid and within reach. They are planned in batches, one
Ray task per batch; each task calls ``tlqg.plan_many`` through
``tlqg.batch.plan_table`` and returns an Arrow table, and the driver writes
the tables, in order, to one Parquet file: one row per plan with the
scenario's parameters, the status, the objective, the controls and the
states.

    python examples/ray_sweep.py --n 1000 --out sweep.parquet

runs on a local Ray (``ray.init()``: every core of this machine). To use a
cluster, start it (``ray start --head`` on one machine, ``ray start
--address=HEAD:6379`` on the others, with ``pip install ./python[ray]`` on
every one) and set ``RAY_ADDRESS=HEAD:6379`` (or pass ``--address``) where
this script runs.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any, Dict, List, Optional

import numpy as np

import tlqg
import tlqg.batch

#: Distance kept between a zone's edge and the start, and the goal ball.
CLEARANCE = 0.25


def _variant(rng: np.random.Generator, index: int) -> Dict[str, Any]:
    """One variant of paper-car, before validation."""
    base = tlqg.Scenario.paper_car().to_dict()
    task = base["task"]
    k, dt, r_u = task["horizon"], base["model"]["dt"], task["control_radius"]
    reach = k * dt * r_u
    # The goal 1 to 3 away in the plane (the reach is 6) in any direction;
    # the start and goal headings within 0.8 and 0.5 rad of that direction.
    angle = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(1.0, min(3.0, 0.5 * reach))
    start = np.array([rng.uniform(0.0, 5.0), rng.uniform(-2.0, 2.0), angle + rng.uniform(-0.8, 0.8)])
    goal_xy = start[:2] + dist * np.array([math.cos(angle), math.sin(angle)])
    goal = np.array([goal_xy[0], goal_xy[1], angle + rng.uniform(-0.5, 0.5)])
    goal_radius = float(rng.uniform(0.1, 0.2))
    # Landmarks around the segment start -> goal.
    lo = np.minimum(start[:2], goal_xy) - 1.0
    hi = np.maximum(start[:2], goal_xy) + 1.0
    landmarks = [[float(v) for v in rng.uniform(lo, hi)] for _ in range(rng.integers(1, 4))]
    # Zones near the straight path, clear of the start and of the goal ball.
    zones: List[Dict[str, Any]] = []
    for _ in range(rng.integers(0, 3)):
        for _attempt in range(50):
            radius = float(rng.uniform(0.15, 0.4))
            s = rng.uniform(0.25, 0.75)
            normal = np.array([-math.sin(angle), math.cos(angle)])
            center = start[:2] + s * (goal_xy - start[:2]) + rng.uniform(-0.3, 0.3) * normal
            clear_start = np.linalg.norm(center - start[:2]) > radius + CLEARANCE
            clear_goal = np.linalg.norm(center - goal_xy) > radius + goal_radius + CLEARANCE
            apart = all(
                np.linalg.norm(center - np.array(z["center"])) > radius + z["radius"] + CLEARANCE for z in zones
            )
            if clear_start and clear_goal and apart:
                zones.append({"center": [float(center[0]), float(center[1])], "radius": radius})
                break
    eps = float(rng.uniform(0.7, 1.3))
    cov = lambda: [float(v) for v in rng.uniform(0.005, 0.02, size=3)]  # noqa: E731
    base["name"] = f"variant-{index}"
    base["noise"] = {"eps": eps, "initial_cov": cov(), "process_cov": cov()}
    base["sensors"] = [
        {
            "kind": "range_bearing",
            "landmarks": landmarks,
            "base_var": float(rng.uniform(0.005, 0.02)),
            "var_per_dist2": float(rng.uniform(0.05, 0.2)),
        }
    ]
    task["start"] = [float(v) for v in start]
    task["goal"] = [float(v) for v in goal]
    task["goal_radius"] = goal_radius
    base["keep_out"] = zones
    return base


def variants(n: int, seed: int = 0) -> List[Dict[str, Any]]:
    """``n`` valid paper-car variants (scenario dicts) drawn from ``seed``:
    the same ``n`` and ``seed`` give the same list, and the first ``m`` of
    ``variants(n)`` are ``variants(m)``."""
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        d = _variant(rng, i)
        tlqg.Scenario.from_dict(d)  # every variant validates (raises otherwise)
        out.append(d)
    return out


class _Progress:
    """tqdm when installed, else a line on standard error now and then."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled, self.t0 = total, 0, enabled, time.perf_counter()
        self.bar = None
        self.last = 0.0
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="plan", file=sys.stderr)
            except ImportError:
                pass

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(n)
            return
        now = time.perf_counter()
        if now - self.last > 1.0 or self.done == self.total:
            self.last = now
            rate = self.done / max(now - self.t0, 1e-9)
            print(f"\r{self.done}/{self.total} plans ({rate:.1f}/s)", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            print(file=sys.stderr)


def sweep(
    scenarios: List[Dict[str, Any]],
    out: Optional[str],
    batch_size: int = 16,
    cpus_per_task: int = 1,
    progress: bool = True,
) -> Dict[str, Any]:
    """Plans ``scenarios`` as Ray tasks of ``batch_size`` plans each (each
    task runs ``plan_many`` on ``cpus_per_task`` threads) on the Ray that
    is initialised, and writes the rows, in order, to the Parquet file
    ``out`` (if given). Returns the table and the timing."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    import ray

    if not ray.is_initialized():
        raise RuntimeError("call ray.init() first")
    task = ray.remote(num_cpus=cpus_per_task)(tlqg.batch.plan_table)
    total_cpus = int(ray.cluster_resources().get("CPU", 1))
    # Enough tasks in flight to keep every core busy, not the whole sweep.
    max_in_flight = max(2, 2 * total_cpus // cpus_per_task)
    batches = [(i, scenarios[i : i + batch_size]) for i in range(0, len(scenarios), batch_size)]
    t0 = time.perf_counter()
    bar = _Progress(len(scenarios), progress)
    pending: Dict[Any, int] = {}
    done: Dict[int, pa.Table] = {}
    tables: List[pa.Table] = []
    writer = None
    next_batch, next_write = 0, 0
    try:
        while next_batch < len(batches) or pending:
            while next_batch < len(batches) and len(pending) < max_in_flight:
                start, batch = batches[next_batch]
                ref = task.remote(batch, list(range(start, start + len(batch))), cpus_per_task)
                pending[ref] = next_batch
                next_batch += 1
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                b = pending.pop(ref)
                done[b] = ray.get(ref)
                bar.update(done[b].num_rows)
            # Write the batches in order as they become contiguous.
            while next_write in done:
                t = done.pop(next_write)
                if out is not None:
                    if writer is None:
                        writer = pq.ParquetWriter(out, t.schema)
                    writer.write_table(t)
                tables.append(t)
                next_write += 1
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    seconds = time.perf_counter() - t0
    table = pa.concat_tables(tables) if tables else tlqg.batch.schema().empty_table()
    return {"table": table, "seconds": seconds, "plans_per_s": len(scenarios) / seconds}


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=200, help="number of variants (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the variants (default 0)")
    p.add_argument("--batch-size", type=int, default=16, help="plans per Ray task (default 16)")
    p.add_argument("--cpus-per-task", type=int, default=1, help="plan_many threads per task (default 1)")
    p.add_argument("--out", default="sweep.parquet", help="Parquet file (default sweep.parquet)")
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (default: RAY_ADDRESS if set, else a local Ray on this machine)",
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    if a.n < 1 or a.batch_size < 1 or a.cpus_per_task < 1:
        p.error("--n, --batch-size and --cpus-per-task must be at least 1")

    import ray

    address = a.address or os.environ.get("RAY_ADDRESS")
    t0 = time.perf_counter()
    # A Ray already initialised in this process (a notebook, a test) is used as it is.
    owns = not ray.is_initialized()
    if owns and address:
        ray.init(address=address)
    elif owns:
        ray.init(num_cpus=a.num_cpus, include_dashboard=False)
    t_init = time.perf_counter() - t0
    scenarios = variants(a.n, a.seed)
    r = sweep(scenarios, a.out, a.batch_size, a.cpus_per_task, progress=not a.no_progress)
    table = r["table"]
    converged = sum(table.column("converged").to_pylist())
    cpus = int(ray.cluster_resources().get("CPU", 0))
    print(
        f"{a.n} plans on {cpus} CPUs in {r['seconds']:.2f} s ({r['plans_per_s']:.1f} plans/s; "
        f"ray.init {t_init:.2f} s); {converged} converged; wrote {a.out}"
    )
    if owns:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
