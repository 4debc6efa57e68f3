"""Planning: the paper's number, the arrays' layout, settings, statuses."""

import copy
import subprocess
import sys

import numpy as np
import pytest

import tlqg
from conftest import PAPER_J


@pytest.fixture(scope="module")
def paper_plan():
    return tlqg.plan()


def objective_of(plan, control_weight):
    """problem.md's J from the plan's arrays: sum over t = 1..K of
    tr(P+_t) + u_{t-1}^T W_u u_{t-1}."""
    w = np.diag(control_weight)
    trace = np.trace(plan.covariances[1:], axis1=1, axis2=2).sum()
    effort = np.einsum("ti,ij,tj->", plan.controls, w, plan.controls)
    return trace + effort


def test_paper_car_reaches_the_reference_objective(paper_plan):
    p = paper_plan
    assert p.converged and p.status == "converged" and p.status_kind == "converged"
    assert abs(p.objective - PAPER_J) < 1e-6
    assert str(p.objective) == "2.1815121"
    assert repr(p.objective) == repr(float(p.objective)) and float(p.objective) != 2.1815121
    # From the default guess, within the bar (the Rust test's too).
    assert 1 <= p.iterations <= 50 and p.attempts == 1
    assert p.total_iterations == p.iterations
    assert (p.horizon, p.nx, p.nu) == (40, 3, 2)
    assert p.states.shape == (41, 3) and p.controls.shape == (40, 2)
    assert p.covariances.shape == (41, 3, 3) and p.priors.shape == (41, 3, 3)
    assert p.gains.shape == (40, 2, 3) and p.policy_error is None
    assert p.states.dtype == np.float64


def test_the_arrays_are_the_plan_of_problem_md(paper_plan):
    p = paper_plan
    # x^p_0 = xbar_0 and the unicycle's dynamics between the planned states.
    np.testing.assert_array_equal(p.states[0], [2.0, -1.0, 0.0])
    dt = 0.1
    x, u = p.states[:-1], p.controls
    f = np.stack(
        [x[:, 0] + dt * u[:, 0] * np.cos(x[:, 2]), x[:, 1] + dt * u[:, 0] * np.sin(x[:, 2]), x[:, 2] + dt * u[:, 1]],
        axis=1,
    )
    np.testing.assert_allclose(p.states[1:], f, atol=1e-9)
    # J recomputed from the covariances and controls.
    assert objective_of(p, [0.02, 0.02]) == pytest.approx(p.objective, rel=1e-12)
    # P+_0 = Sigma_x0, symmetric positive definite covariances, shrinking by the update.
    np.testing.assert_allclose(p.covariances[0], 0.01 * np.eye(3))
    np.testing.assert_allclose(p.covariances, np.transpose(p.covariances, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(p.covariances) > 0)
    assert np.all(np.trace(p.covariances[1:], axis1=1, axis2=2) <= np.trace(p.priors[1:], axis1=1, axis2=2))
    # Goal, control ball and the keep-out zone, with the margins reported.
    r = p.residuals
    assert np.linalg.norm(p.states[-1] - [3.0, 1.0, 0.0]) <= 0.1 + 1e-6
    assert r["goal_margin"] == pytest.approx(0.1 - np.linalg.norm(p.states[-1] - [3.0, 1.0, 0.0]), abs=1e-12)
    np.testing.assert_allclose(r["control_margin"], 1.5 - np.linalg.norm(p.controls, axis=1), atol=1e-12)
    dist = np.linalg.norm(p.states[1:, :2] - [2.4, 0.1], axis=1) - 0.4
    assert r["keep_out_margin"].shape == (1, 40)
    np.testing.assert_allclose(r["keep_out_margin"][0], dist, atol=1e-12)
    # The zone is active at the optimum (problem.md): touched, not entered.
    assert -1e-6 <= dist.min() < 1e-6
    # The path passes right of the zone (larger x than its centre where closest).
    assert p.states[1 + dist.argmin(), 0] > 2.4
    assert r["primal_inf"] < 1e-6 and r["dual_inf"] < 1e-6
    # The iteration log ends at the plan.
    h = p.history
    assert len(h["objective"]) == p.iterations + 1
    assert h["objective"][-1] == pytest.approx(p.objective, rel=1e-12)
    assert p.timings["total"] == p.solve_time > 0


def test_the_gains_are_the_lqr_of_problem_md(paper_plan):
    p = paper_plan
    dt, wx, wu = 0.1, np.eye(3), 0.02 * np.eye(2)
    pf = wx
    for t in range(39, -1, -1):
        th, v = p.states[t, 2], p.controls[t, 0]
        a = np.array([[1, 0, -dt * v * np.sin(th)], [0, 1, dt * v * np.cos(th)], [0, 0, 1]])
        b = np.array([[dt * np.cos(th), 0], [dt * np.sin(th), 0], [0, dt]])
        s = wu + b.T @ pf @ b
        gain = np.linalg.solve(s, b.T @ pf @ a)
        np.testing.assert_allclose(p.gains[t], gain, rtol=1e-9, atol=1e-12)
        pf = a.T @ pf @ a - a.T @ pf @ b @ gain + wx
        pf = (pf + pf.T) / 2


def test_the_arrays_are_copies(paper_plan):
    s = paper_plan.states
    s[:] = 0
    assert paper_plan.states[0, 0] == 2.0


def test_settings_reach_the_solver_and_a_failed_solve_returns_its_plan():
    p = tlqg.plan(max_iter=3)
    assert not p.converged
    assert p.status_kind == "iteration_limit" and p.status == "iteration limit reached"
    assert p.iterations <= 3 and p.attempts > 1
    assert p.states.shape == (41, 3) and np.all(np.isfinite(p.states))
    m = tlqg.plan(multistart=True)
    # The default guess and the two guesses that pass the screen (rollout
    # objective below 1.5 times the default plan's, another path class).
    assert m.converged and m.attempts == 3
    assert m.objective <= tlqg.plan().objective + 1e-9
    # Paper-car's steps never need the second-order correction: the same
    # plan without it.
    s = tlqg.plan(second_order_correction=False)
    assert s.converged and abs(s.objective - tlqg.plan().objective) <= 1e-12


@pytest.mark.parametrize(
    "settings,field,fragment",
    [
        ({"max_iter": 0}, "solver.max_iter", "at least 1"),
        ({"max_iter": 2.5}, "solver.max_iter", "invalid type"),
        ({"max_time_s": -1.0}, "solver.max_time_s", "must be positive"),
        ({"tol_primal": 0.0}, "solver.tol_primal", "must be positive"),
        ({"tol_dual": float("inf")}, "solver.tol_dual", "not a finite number"),
        ({"tol_compl": "small"}, "solver.tol_compl", "invalid type"),
        ({"multistart": 1}, "solver.multistart", "invalid type"),
        ({"second_order_correction": "yes"}, "solver.second_order_correction", "invalid type"),
        ({"max_iterations": 10}, "solver.max_iterations", "unknown field"),
        ({"max_iter": None}, "solver.max_iter", "None"),
    ],
)
def test_bad_settings_name_the_setting(settings, field, fragment):
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.plan(**settings)
    assert info.value.field == field and fragment in info.value.message, str(info.value)
    with pytest.raises(tlqg.ScenarioError) as many:
        tlqg.plan_many([tlqg.Scenario()], **settings)
    assert many.value.field == field


def model_dict(kind, nx, extra=None):
    """paper-car's task with another model kind."""
    d = copy.deepcopy(tlqg.Scenario.paper_car().to_dict())
    d["name"] = kind
    d["model"] = {"kind": kind, "dt": 0.1, **(extra or {})}
    pad = [0.0] * (nx - 2)
    d["noise"]["initial_cov"] = [0.01] * nx
    d["noise"]["process_cov"] = [0.01] * nx
    d["task"]["start"] = [2.0, -1.0] + pad
    d["task"]["goal"] = [3.0, 1.0] + pad
    d["policy"]["state_weight"] = [1.0] * nx
    return d


@pytest.mark.parametrize(
    "kind,nx,extra",
    [("unicycle", 3, None), ("bicycle", 4, {"wheelbase": 0.5}), ("point", 2, None), ("double_integrator", 4, None)],
)
def test_every_model_kind_plans_with_its_own_shapes(kind, nx, extra):
    s = tlqg.Scenario.from_dict(model_dict(kind, nx, extra))
    assert (s.kind, s.nx, s.nu) == (kind, nx, 2)
    p = tlqg.plan(s)
    assert p.model == kind and p.converged, p.status
    assert p.states.shape == (41, nx) and p.covariances.shape == (41, nx, nx)
    assert p.controls.shape == (40, 2) and p.gains.shape == (40, 2, nx)
    assert objective_of(p, [0.02, 0.02]) == pytest.approx(p.objective, rel=1e-12)
    np.testing.assert_array_equal(p.states[0], s.to_dict()["task"]["start"])


def test_plan_takes_dicts_text_and_paths(tmp_path, paper):
    ref = tlqg.plan().objective
    path = tmp_path / "p.toml"
    path.write_text(tlqg.PAPER_CAR_TOML)
    for arg in (None, tlqg.Scenario(), paper, tlqg.PAPER_CAR_TOML, path, str(path)):
        assert tlqg.plan(arg).objective == ref


def test_verbose_prints_the_iteration_table(capfd):
    tlqg.plan(verbose=True)
    err = capfd.readouterr().err
    assert "iter" in err and len(err.splitlines()) > 21


def test_the_readme_command_prints_the_paper_objective():
    out = subprocess.run(
        [sys.executable, "-c", "import tlqg; print(tlqg.plan().objective)"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert out == "2.1815121\n"
