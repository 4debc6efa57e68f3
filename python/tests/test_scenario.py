"""Scenarios from TOML and dicts: one parser, one set of rules and messages."""

import copy
import math
import pathlib
import pickle

import numpy as np
import pytest

import tlqg

DELETE = object()


def mutate(d, path, value):
    d = copy.deepcopy(d)
    node = d
    for p in path[:-1]:
        node = node[p]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


# (path, value, field the error names, a piece of its message, same error from a file?)
BAD = [
    (("name",), 5, "name", "invalid type", True),
    (("extra",), 1, "extra", "unknown field", True),
    (("model",), DELETE, "model", "missing field", True),
    (("model", "kind"), "boat", "model.kind", "unknown model kind", True),
    (("model", "kind"), DELETE, "model.kind", "missing field", True),
    (("model", "dt"), 0.0, "model.dt", "must be positive", True),
    (("model", "dt"), math.nan, "model.dt", "not a finite number", True),
    (("model", "dt"), "0.1", "model.dt", "invalid type", True),
    (("model", "wheelbase"), 1.0, "model.wheelbase", "only bicycles", True),
    (("model", "color"), "red", "model.color", "unknown field", True),
    (("noise", "eps"), -1.0, "noise.eps", "must be positive", True),
    (("noise", "initial_cov"), [0.01, 0.01], "noise.initial_cov", "has 2 entries", True),
    (("noise", "initial_cov"), [0.01, 0.0, 0.01], "noise.initial_cov", "entry 1 is 0", True),
    (("noise", "process_cov"), [0.01, -0.01, 0.01], "noise.process_cov", "negative", True),
    (("noise", "process_cov"), 0.01, "noise.process_cov", "invalid type", True),
    (("sensors",), [], "sensors", "at least one", True),
    (("sensors", 0, "kind"), "sonar", "sensors[0].kind", "unknown sensor kind", True),
    (("sensors", 0, "landmarks"), [], "sensors[0].landmarks", "no landmarks", True),
    (("sensors", 0, "landmarks"), [[1.2, 0.4, 9.0]], "sensors[0].landmarks", "two numbers", True),
    (("sensors", 0, "landmarks"), [[1.2, math.inf]], "sensors[0].landmarks", "not finite", True),
    (("sensors", 0, "landmarks"), DELETE, "sensors[0].landmarks", "needs landmarks", True),
    (("sensors", 0, "light"), [0.0, 0.0], "sensors[0].light", "only position sensors", True),
    (("sensors", 0, "base_var"), 0.0, "sensors[0].base_var", "must be positive", True),
    (("sensors", 0, "var_per_dist2"), -0.1, "sensors[0].var_per_dist2", "must not be negative", True),
    (("task", "start"), [2.0, -1.0], "task.start", "has 2 entries", True),
    (("task", "start"), [2.0, -1.0, math.inf], "task.start", "not a finite number", True),
    (("task", "goal"), [30.0, 1.0, 0.0], "task.goal", "out of reach", True),
    (("task", "goal_radius"), 0.0, "task.goal_radius", "must be positive", True),
    (("task", "goal_margin"), 0.2, "task.goal_margin", "below goal_radius", True),
    (("task", "horizon"), 0, "task.horizon", "at least 1", True),
    (("task", "horizon"), 40.5, "task.horizon", "invalid type", True),
    (("task", "horizon"), 200_000, "task.horizon", "at most 100000", True),
    (("task", "horizon"), 2**70, "task.horizon", "too large", False),
    (("task", "control_radius"), -1.5, "task.control_radius", "must be positive", True),
    (("task", "control_weight"), [0.02], "task.control_weight", "has 1 entries", True),
    (("task", "control_weight"), [0.02, -0.02], "task.control_weight", "entry 1", True),
    (("task",), DELETE, "task", "missing field", True),
    (("keep_out", 0, "center"), [2.4], "keep_out[0].center", "two numbers", True),
    (("keep_out", 0, "radius"), -0.4, "keep_out[0].radius", "must be positive", True),
    (("keep_out", 0, "margin"), -0.1, "keep_out[0].margin", "must not be negative", True),
    (("keep_out", 0, "center"), [2.0, -1.0], "task.start", "inside keep-out zone 0", True),
    (("policy", "state_weight"), [1.0, -1.0, 1.0], "policy.state_weight", "negative", True),
    (("policy", "state_weight"), [1.0, 1.0], "policy.state_weight", "has 2 entries", True),
    (("solver",), {"max_iter": 0}, "solver.max_iter", "at least 1", True),
    (("solver",), {"max_time_s": 1e9}, "solver.max_time_s", "at most 86400", True),
    (("solver",), {"tol_primal": 0.0}, "solver.tol_primal", "must be positive", True),
    (("solver",), {"tol_dual": -1.0}, "solver.tol_dual", "must be positive", True),
    (("solver",), {"tol_compl": math.nan}, "solver.tol_compl", "not a finite number", True),
    (("solver",), {"multistart": "yes"}, "solver.multistart", "invalid type", True),
    (("solver",), {"max_iterations": 5}, "solver.max_iterations", "unknown field", True),
    (("simulation",), {"runs": 0}, "simulation.runs", "at least 1", True),
    (("simulation",), {"runs": 10**9}, "simulation.runs", "at most 100000000", True),
    (("simulation",), {"seed": -1}, "simulation.seed", "at least 0", True),
    (("simulation",), {"replan_threshold": 0.0}, "simulation.replan_threshold", "must be positive", True),
    # Python values TOML has no word for.
    (("policy", "state_weight"), None, "policy.state_weight", "None", False),
    (("task", "start"), [2.0, None, 0.0], "task.start[1]", "None", False),
    (("task", 5), 1, "task", "not a string", False),
    (("task", "start"), {1, 2, 3}, "task.start", "type set", False),
]


@pytest.mark.parametrize("path,value,field,fragment,as_file", BAD, ids=[f"{b[2]}:{b[3]}" for b in BAD])
def test_a_bad_dict_names_its_field_as_a_file_does(paper, toml_text, path, value, field, fragment, as_file):
    bad = mutate(paper, path, value)
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.Scenario.from_dict(bad)
    e = info.value
    assert isinstance(e, ValueError)
    assert e.field == field, str(e)
    assert fragment in e.message, str(e)
    assert str(e) == f"{field}: {e.message}"
    assert e.source == "<dict>" and e.line is None
    if as_file:
        with pytest.raises(tlqg.ScenarioError) as from_file:
            tlqg.Scenario.from_toml(toml_text(bad))
        f = from_file.value
        # The same rule and the same words; a file's error also has its line.
        assert (f.field, f.message) == (e.field, e.message)
        assert f.source == "<text>" and f.line >= 1
        assert str(f) == f"<text>:{f.line}: {f.field}: {f.message}"


def test_the_paper_scenario_round_trips_through_dicts_toml_and_pickle(paper, toml_text, tmp_path):
    s = tlqg.Scenario.paper_car()
    assert s == tlqg.Scenario() == tlqg.Scenario.from_toml(tlqg.PAPER_CAR_TOML)
    assert (s.name, s.kind, s.nx, s.nu, s.horizon) == ("paper-car", "unicycle", 3, 2, 40)
    assert s.source == "<embedded paper-car>"
    assert paper["task"]["start"] == [2.0, -1.0, 0.0]
    assert paper["sensors"][0]["landmarks"] == [[1.2, 0.4], [4.0, 0.6]]
    assert paper["keep_out"] == [{"center": [2.4, 0.1], "radius": 0.4}]
    assert tlqg.Scenario.from_dict(paper) == s
    assert tlqg.Scenario.from_toml(toml_text(paper)) == s
    assert tlqg.Scenario.from_toml(s.to_toml()) == s
    u = pickle.loads(pickle.dumps(s))
    assert u == s and u.to_toml() == s.to_toml() and u.source == s.source
    path = tmp_path / "paper.toml"
    path.write_text(s.to_toml())
    assert tlqg.Scenario.from_toml(path) == s
    assert tlqg.Scenario.from_toml(str(path)).source == str(path)
    changed = mutate(paper, ("task", "horizon"), 41)
    assert tlqg.Scenario.from_dict(changed) != s
    assert tlqg.Scenario.from_dict(changed).horizon == 41
    assert "horizon=40" in repr(s)


def test_a_file_error_names_the_path_and_line(tmp_path, paper, toml_text):
    path = tmp_path / "bad.toml"
    path.write_text(toml_text(mutate(paper, ("model", "dt"), -0.1)))
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.Scenario.from_toml(pathlib.Path(path))
    e = info.value
    lines = path.read_text().splitlines()
    assert lines[e.line - 1].startswith("dt = -0.1")
    assert str(e) == f"{path}:{e.line}: model.dt: -0.1 must be positive"
    with pytest.raises(FileNotFoundError):
        tlqg.Scenario.from_toml(tmp_path / "missing.toml")
    with pytest.raises(tlqg.ScenarioError) as syntax:
        tlqg.Scenario.from_toml("name = \n")
    assert syntax.value.line == 1


def test_wrong_python_types_are_type_errors():
    with pytest.raises(TypeError):
        tlqg.Scenario.from_dict("name = 'x'")
    with pytest.raises(TypeError):
        tlqg.Scenario.from_toml(12)
    with pytest.raises(TypeError):
        tlqg.plan(12)


def test_numpy_values_are_read_as_their_python_values(paper):
    n = mutate(paper, ("task", "start"), np.array([2.0, -1.0, 0.0]))
    n = mutate(n, ("task", "horizon"), np.int64(40))
    n = mutate(n, ("sensors", 0, "landmarks"), np.array([[1.2, 0.4], [4.0, 0.6]]))
    n = mutate(n, ("noise", "eps"), np.float64(1.0))
    assert tlqg.Scenario.from_dict(n) == tlqg.Scenario.paper_car()
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.Scenario.from_dict(mutate(paper, ("task", "start"), np.zeros(4)))
    assert info.value.field == "task.start"


def test_a_scenario_error_pickles_with_its_fields(paper):
    with pytest.raises(tlqg.ScenarioError) as info:
        tlqg.Scenario.from_dict(mutate(paper, ("model", "dt"), 0.0))
    e = pickle.loads(pickle.dumps(info.value))
    assert isinstance(e, tlqg.ScenarioError)
    assert (e.field, e.message, e.line) == ("model.dt", "0 must be positive", None)
