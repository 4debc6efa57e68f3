"""plan_many: the same plans as one at a time, in order, in parallel."""

import pickle
import threading
import time

import numpy as np
import pytest

import tlqg
from ray_sweep import variants


@pytest.fixture(scope="module")
def scenarios():
    return [tlqg.Scenario.from_dict(d) for d in variants(8, seed=11)]


@pytest.fixture(scope="module")
def sequential(scenarios):
    return [tlqg.plan(s) for s in scenarios]


def same(a, b):
    assert a.scenario == b.scenario
    assert a.status == b.status
    assert float(a.objective) == float(b.objective)
    assert a.iterations == b.iterations and a.attempts == b.attempts
    for key in ("states", "controls", "covariances", "gains"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_the_variants_are_different_problems(scenarios, sequential):
    objectives = {float(p.objective) for p in sequential}
    assert len(objectives) == len(scenarios)
    starts = {tuple(s.to_dict()["task"]["start"]) for s in scenarios}
    assert len(starts) == len(scenarios)
    assert sum(p.converged for p in sequential) >= 6


@pytest.mark.parametrize("threads", [1, 2, 3, None])
def test_plan_many_equals_plan_one_at_a_time(scenarios, sequential, threads):
    many = tlqg.plan_many(scenarios, threads=threads)
    assert len(many) == len(sequential)
    for a, b in zip(many, sequential):
        same(a, b)


def test_plan_many_takes_dicts_text_and_generators(scenarios, sequential):
    mixed = [s.to_dict() if i % 2 else s.to_toml() for i, s in enumerate(scenarios)]
    for a, b in zip(tlqg.plan_many(iter(mixed), threads=2), sequential):
        same(a, b)
    assert tlqg.plan_many([], threads=2) == []


def test_plan_many_applies_settings_to_every_scenario(scenarios):
    few = tlqg.plan_many(scenarios[:3], threads=2, max_iter=2)
    assert all(p.status_kind == "iteration_limit" for p in few)


def test_bad_arguments_of_plan_many():
    with pytest.raises(ValueError):
        tlqg.plan_many([tlqg.Scenario()], threads=0)
    with pytest.raises(ValueError):
        tlqg.plan_many([tlqg.Scenario()], threads=-3)
    with pytest.raises(ValueError):
        tlqg.plan_many([tlqg.Scenario()], threads=10**30)
    with pytest.raises(TypeError):
        tlqg.plan_many([tlqg.Scenario()], threads="2")
    with pytest.raises(TypeError):
        tlqg.plan_many(tlqg.Scenario())
    bad = tlqg.Scenario().to_dict()
    bad["task"]["horizon"] = -4
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.plan_many([tlqg.Scenario(), bad])
    assert info.value.field == "task.horizon"
    assert str(info.value).startswith("scenarios[1]: task.horizon:")


def test_plan_many_releases_the_interpreter(scenarios):
    """Python threads run while plan_many solves (it would block them
    all if it held the GIL)."""
    done = threading.Event()
    plans = []

    def work():
        plans.extend(tlqg.plan_many(scenarios * 2, threads=1))
        done.set()

    t = threading.Thread(target=work)
    ticks = 0
    t0 = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    elapsed = time.perf_counter() - t0
    assert len(plans) == 2 * len(scenarios)
    # The solves take several hundred milliseconds even in a release build.
    # With the GIL held this thread could not tick at all while they ran;
    # released, it ticks about every millisecond (every 25 ms is asked, for
    # a loaded machine).
    assert elapsed > 0.2 and ticks > elapsed / 0.025, (ticks, elapsed)


def test_plans_pickle(sequential):
    for p in sequential[:3]:
        q = pickle.loads(pickle.dumps(p))
        same(q, p)
        assert q.to_dict().keys() == p.to_dict().keys()
        for key, value in p.to_dict().items():
            other = q.to_dict()[key]
            if isinstance(value, dict):
                for k in value:
                    np.testing.assert_array_equal(value[k], other[k], err_msg=f"{key}.{k}")
            else:
                np.testing.assert_array_equal(value, other, err_msg=key)
        np.testing.assert_array_equal(q.priors, p.priors)
        assert q.policy_error is None and q.solve_time == p.solve_time


def test_a_corrupt_plan_state_is_a_value_error(sequential):
    d = sequential[0].to_dict()
    d["states"] = d["states"][:-1]
    with pytest.raises(ValueError, match="states has shape"):
        tlqg.Plan._from_dict(d)
