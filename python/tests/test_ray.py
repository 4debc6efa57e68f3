"""The Ray sweep on a local 2-CPU Ray: the same plans as plan_many, and
a Parquet file that reads back."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

import tlqg
import tlqg.batch

ray = pytest.importorskip("ray")

from ray_sweep import main, sweep, variants  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_variants_are_reproducible_and_valid():
    a, b = variants(12, seed=5), variants(12, seed=5)
    assert a == b
    assert variants(5, seed=5) == a[:5]
    assert variants(12, seed=6) != a
    for d in a:
        s = tlqg.Scenario.from_dict(d)
        start, goal = np.array(d["task"]["start"]), np.array(d["task"]["goal"])
        assert 1.0 <= np.linalg.norm(goal[:2] - start[:2]) <= 3.0
        for z in d["keep_out"]:
            assert np.linalg.norm(start[:2] - z["center"]) > z["radius"]
            assert np.linalg.norm(goal[:2] - z["center"]) > z["radius"] + d["task"]["goal_radius"]
        assert s.kind == "unicycle" and s.horizon == 40
    assert {len(d["keep_out"]) for d in a} >= {0, 1, 2}
    assert len({d["noise"]["eps"] for d in a}) == 12


def test_the_ray_sweep_equals_plan_many_and_reads_back(local_ray, tmp_path):
    scenarios = variants(20, seed=1)
    out = tmp_path / "sweep.parquet"
    r = sweep(scenarios, str(out), batch_size=3, cpus_per_task=1, progress=False)
    assert r["plans_per_s"] > 0
    local = tlqg.plan_many([tlqg.Scenario.from_dict(d) for d in scenarios], threads=2)
    table = pq.read_table(out)
    assert table.schema.equals(tlqg.batch.schema())
    assert table.num_rows == 20
    rows = table.to_pylist()
    assert [row["index"] for row in rows] == list(range(20))
    for d, p, row in zip(scenarios, local, rows):
        assert row["name"] == d["name"] == p.scenario
        assert row["objective"] == float(p.objective)
        assert row["status"] == p.status and row["converged"] == p.converged
        assert row["iterations"] == p.iterations
        np.testing.assert_array_equal(np.array(row["controls"]), p.controls)
        np.testing.assert_array_equal(np.array(row["states"]), p.states)
        # The scenario's parameters, and the whole scenario, in the row.
        assert row["start"] == d["task"]["start"] and row["goal"] == d["task"]["goal"]
        assert row["landmarks"] == d["sensors"][0]["landmarks"]
        assert row["keep_out_radii"] == [z["radius"] for z in d["keep_out"]]
        assert row["eps"] == d["noise"]["eps"]
        assert tlqg.Scenario.from_toml(row["scenario_toml"]) == tlqg.Scenario.from_dict(d)
    assert sum(table.column("converged").to_pylist()) >= 15


def test_the_script_writes_its_dataset(local_ray, tmp_path, capsys):
    out = tmp_path / "cli.parquet"
    assert main(["--n", "6", "--batch-size", "4", "--out", str(out), "--no-progress", "--seed", "2"]) == 0
    assert "6 plans on 2 CPUs" in capsys.readouterr().out
    t = pq.read_table(out)
    assert t.num_rows == 6
    expected = [float(p.objective) for p in tlqg.plan_many([tlqg.Scenario.from_dict(d) for d in variants(6, seed=2)])]
    assert t.column("objective").to_pylist() == expected
    json.dumps(t.slice(0, 1).to_pylist()[0])  # plain values all through
