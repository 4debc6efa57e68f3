"""simulate: the Monte Carlo of the closed loop, as tlqg simulate."""

import pickle

import numpy as np
import pytest

import tlqg


@pytest.fixture(scope="module")
def plan():
    return tlqg.plan()


@pytest.fixture(scope="module")
def stats(plan):
    return tlqg.simulate(None, plan, runs=200, seed=3, trajectories=True)


def test_the_statistics_are_those_of_the_runs(plan, stats):
    st = stats
    assert st["scenario"] == "paper-car" and st["plan_status"] == "converged"
    assert st["runs"] == 200 and st["seed"] == 3
    assert st["nominal_cost"] == float(plan.objective)
    costs = st["costs"]
    assert costs.shape == (200,) and len(set(costs.tolist())) == 200
    assert st["cost_mean"] == pytest.approx(costs.mean(), rel=1e-12)
    assert st["cost_std"] == pytest.approx(costs.std(ddof=1), rel=1e-9)
    assert st["error_mean"] == pytest.approx(costs.mean() - st["nominal_cost"], abs=1e-12)
    assert st["goal_rate"] == st["reached_goal"].mean()
    assert st["keep_out_rate"] == st["entered_keep_out"].mean()
    assert st["terminal_distance_mean"] == pytest.approx(st["terminal_distance"].mean(), rel=1e-12)
    assert st["estimation_error"] == pytest.approx(st["rms_error"].mean(), rel=1e-12)
    # The closed loop tracks the plan: realised costs near J^p (the
    # separation result at eps = 1), most runs end near the goal.
    assert abs(st["error_mean"]) < 0.5 * st["nominal_cost"]
    assert 0.0 < st["goal_rate"] <= 1.0
    assert st["terminal_distance_mean"] < 0.5
    assert st["replans_mean"] == 0.0


def test_the_trajectories(plan, stats):
    st = stats
    assert st["true_states"].shape == (200, 41, 3)
    assert st["estimates"].shape == (200, 41, 3)
    assert st["estimate_covariances"].shape == (200, 41, 3, 3)
    assert st["controls"].shape == (200, 40, 2)
    # The EKF starts at the prior; the true starts are sampled around it.
    np.testing.assert_array_equal(st["estimates"][:, 0], np.tile(plan.states[0], (200, 1)))
    np.testing.assert_array_equal(st["estimate_covariances"][0, 0], plan.covariances[0])
    spread = st["true_states"][:, 0].std(axis=0)
    np.testing.assert_allclose(spread, 0.1, rtol=0.25)  # sqrt(0.01)
    # Applied controls are within the control ball; the true terminal
    # distances are those of the final true states.
    assert np.all(np.linalg.norm(st["controls"], axis=2) <= 1.5 + 1e-12)
    d = np.linalg.norm(st["true_states"][:, -1] - [3.0, 1.0, 0.0], axis=1)
    np.testing.assert_allclose(st["terminal_distance"], d, rtol=1e-12)
    np.testing.assert_array_equal(st["reached_goal"], d <= 0.1)
    assert st["max_deviations"].shape == (200,)
    dev = np.linalg.norm(st["true_states"][:, 1:] - plan.states[1:], axis=2).max(axis=1)
    np.testing.assert_allclose(st["max_deviations"], dev, rtol=1e-12)


def test_statistics_do_not_depend_on_threads_or_on_keeping_trajectories(plan, stats):
    keys = ["cost_mean", "cost_std", "goal_rate", "keep_out_rate", "estimation_error", "error_skewness"]
    for threads in (1, 2):
        other = tlqg.simulate(None, plan, runs=200, seed=3, threads=threads)
        assert "true_states" not in other
        for k in keys:
            assert other[k] == stats[k], k
        np.testing.assert_array_equal(other["costs"], stats["costs"])
    changed = tlqg.simulate(None, plan, runs=200, seed=4)
    assert changed["cost_mean"] != stats["cost_mean"]


def test_simulate_plans_when_no_plan_is_given_and_takes_a_pickled_plan(plan):
    a = tlqg.simulate(runs=50, seed=1)
    assert float(a["plan"].objective) == float(plan.objective)
    b = tlqg.simulate(tlqg.Scenario(), pickle.loads(pickle.dumps(plan)), runs=50, seed=1)
    np.testing.assert_array_equal(a["costs"], b["costs"])


def test_the_scenario_runs_and_seed_are_the_defaults(plan):
    d = tlqg.Scenario().to_dict()
    d["simulation"] = {"runs": 30, "seed": 9}
    st = tlqg.simulate(d, plan)
    assert (st["runs"], st["seed"]) == (30, 9)
    again = tlqg.simulate(None, plan, runs=30, seed=9)
    np.testing.assert_array_equal(st["costs"], again["costs"])


def test_replanning_from_the_scenario():
    d = tlqg.Scenario().to_dict()
    d["simulation"] = {"replan_threshold": 1.0}
    st = tlqg.simulate(d, runs=40, seed=2)
    assert st["replans_mean"] > 0


def test_bad_simulation_arguments(plan):
    with pytest.raises(ValueError, match="runs"):
        tlqg.simulate(None, plan, runs=0)
    with pytest.raises(ValueError, match="runs"):
        tlqg.simulate(None, plan, runs=-5)
    with pytest.raises(ValueError, match="seed"):
        tlqg.simulate(None, plan, runs=5, seed=-1)
    with pytest.raises(TypeError):
        tlqg.simulate(None, plan, runs=5.0)
    # Allowed by the file format, but more runs than memory holds: refused up front.
    with pytest.raises(ValueError, match="GB"):
        tlqg.simulate(None, plan, runs=tlqg.MAX_RUNS)
    with pytest.raises(TypeError):
        tlqg.simulate(None, "plan")
    other = tlqg.Scenario().to_dict()
    other["task"]["start"] = [2.0, -0.9, 0.0]
    with pytest.raises(tlqg.SolveError, match="starts at"):
        tlqg.simulate(other, plan, runs=5)
    other["task"]["horizon"] = 30
    with pytest.raises(tlqg.SolveError, match="horizon"):
        tlqg.simulate(other, plan, runs=5)
    point = tlqg.Scenario().to_dict()
    point["model"]["kind"] = "point"
    for key in ("initial_cov", "process_cov"):
        point["noise"][key] = [0.01, 0.01]
    point["task"]["start"], point["task"]["goal"] = [2.0, -1.0], [3.0, 1.0]
    point["policy"]["state_weight"] = [1.0, 1.0]
    with pytest.raises(tlqg.SolveError, match="unicycle"):
        tlqg.simulate(point, plan, runs=5)
