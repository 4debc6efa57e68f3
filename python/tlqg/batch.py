"""Plans as table rows: many scenarios planned with :func:`tlqg.plan_many`
and returned as a :class:`pyarrow.Table`, one row per plan (the scenario's
parameters, how the solve ended, the controls and the states).

This is the unit of work of the Ray sweep (``examples/ray_sweep.py``): a
Ray task runs :func:`plan_table` on a batch, so the workers need only
``tlqg`` (and pyarrow) installed. pyarrow is imported when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Mapping, Optional, Sequence, Union

from . import _tlqg
from ._tlqg import Plan, Scenario

if TYPE_CHECKING:
    import pyarrow

ScenarioLike = Union[Scenario, Mapping[str, Any], str]


def schema() -> "pyarrow.Schema":
    """The Arrow schema of :func:`plan_table`'s rows."""
    import pyarrow as pa

    vec = pa.list_(pa.float64())
    mat = pa.list_(vec)
    return pa.schema(
        [
            ("index", pa.int64()),
            ("name", pa.string()),
            ("kind", pa.string()),
            ("horizon", pa.int64()),
            ("dt", pa.float64()),
            ("eps", pa.float64()),
            ("initial_cov", vec),
            ("process_cov", vec),
            ("start", vec),
            ("goal", vec),
            ("goal_radius", pa.float64()),
            ("control_radius", pa.float64()),
            ("landmarks", mat),
            ("lights", mat),
            ("keep_out_centers", mat),
            ("keep_out_radii", vec),
            ("scenario_toml", pa.string()),
            ("status", pa.string()),
            ("status_kind", pa.string()),
            ("converged", pa.bool_()),
            ("objective", pa.float64()),
            ("iterations", pa.int64()),
            ("attempts", pa.int64()),
            ("solve_time_s", pa.float64()),
            ("goal_margin", pa.float64()),
            ("controls", mat),
            ("states", mat),
        ]
    )


def _as_scenario(s: ScenarioLike) -> Scenario:
    if isinstance(s, Scenario):
        return s
    if isinstance(s, Mapping):
        return Scenario.from_dict(dict(s))
    return Scenario.from_toml(s)


def row(index: int, scenario: Scenario, plan: Plan) -> dict:
    """One row of :func:`plan_table` (a dict keyed by :func:`schema`'s names)."""
    d = scenario.to_dict()
    model, noise, task = d["model"], d["noise"], d["task"]
    landmarks = [list(map(float, p)) for s in d["sensors"] for p in s.get("landmarks", [])]
    lights = [list(map(float, s["light"])) for s in d["sensors"] if "light" in s]
    zones = d.get("keep_out", [])
    return {
        "index": int(index),
        "name": scenario.name,
        "kind": scenario.kind,
        "horizon": scenario.horizon,
        "dt": float(model["dt"]),
        "eps": float(noise["eps"]),
        "initial_cov": [float(v) for v in noise["initial_cov"]],
        "process_cov": [float(v) for v in noise["process_cov"]],
        "start": [float(v) for v in task["start"]],
        "goal": [float(v) for v in task["goal"]],
        "goal_radius": float(task["goal_radius"]),
        "control_radius": float(task["control_radius"]),
        "landmarks": landmarks,
        "lights": lights,
        "keep_out_centers": [[float(v) for v in z["center"]] for z in zones],
        "keep_out_radii": [float(z["radius"]) for z in zones],
        "scenario_toml": scenario.to_toml(),
        "status": plan.status,
        "status_kind": plan.status_kind,
        "converged": plan.converged,
        "objective": plan.objective,
        "iterations": plan.iterations,
        "attempts": plan.attempts,
        "solve_time_s": plan.solve_time,
        "goal_margin": plan.residuals["goal_margin"],
        "controls": plan.controls.tolist(),
        "states": plan.states.tolist(),
    }


def plan_table(
    scenarios: Iterable[ScenarioLike],
    indices: Optional[Sequence[int]] = None,
    threads: Optional[int] = None,
    **settings: Any,
) -> "pyarrow.Table":
    """Plans ``scenarios`` with :func:`tlqg.plan_many` (``threads``,
    ``settings`` as there) and returns one row per plan, in order;
    ``indices`` (default ``0, 1, ...``) fill the ``index`` column."""
    import pyarrow as pa

    scs = [_as_scenario(s) for s in scenarios]
    if indices is None:
        indices = range(len(scs))
    if len(indices) != len(scs):
        raise ValueError(f"{len(indices)} indices for {len(scs)} scenarios")
    plans = _tlqg.plan_many(scs, threads=threads, **settings)
    rows = [row(i, s, p) for i, s, p in zip(indices, scs, plans)]
    return pa.Table.from_pylist(rows, schema=schema())
