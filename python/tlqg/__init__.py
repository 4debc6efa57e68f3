"""T-LQG belief-space planning in Python.

Plan a nominal trajectory that minimises the Kalman filter's predicted
uncertainty (trace of the posterior covariance) plus control effort under a
goal ball, a control ball and keep-out zones; wrap LQR feedback around it;
execute it with an extended Kalman filter in a Monte Carlo. The planner is
the Rust crate ``tlqg``; this package gives Python everything its scenario
files can express (``docs/scenario.md`` of the repository), numpy in and out.

>>> import tlqg
>>> plan = tlqg.plan()                      # the paper's scenario (paper-car)
>>> round(plan.objective, 7), plan.states.shape, plan.controls.shape
(2.1815121, (41, 3), (40, 2))
"""

from ._objective import Objective
from ._tlqg import (
    MAX_RUNS,
    PAPER_CAR_TOML,
    Plan,
    Scenario,
    ScenarioError,
    SolveError,
    plan,
    plan_many,
    simulate,
)

try:
    from importlib.metadata import version as _version

    __version__ = _version("tlqg")
except Exception:  # pragma: no cover - not installed as a distribution
    __version__ = "0+unknown"

__all__ = [
    "MAX_RUNS",
    "Objective",
    "PAPER_CAR_TOML",
    "Plan",
    "Scenario",
    "ScenarioError",
    "SolveError",
    "plan",
    "plan_many",
    "simulate",
]
