"""Type stubs of the extension module ``tlqg._tlqg`` (built from python/src)."""

import os
from typing import Any, Dict, Iterable, List, Mapping, Optional, Union, final

import numpy as np
import numpy.typing as npt

from ._objective import Objective

_FloatArray = npt.NDArray[np.float64]

__all__ = [
    "MAX_RUNS",
    "PAPER_CAR_TOML",
    "Plan",
    "Scenario",
    "ScenarioError",
    "SolveError",
    "plan",
    "plan_many",
    "simulate",
]

#: The paper's scenario (``scenarios/paper_car.toml``) as TOML text.
PAPER_CAR_TOML: str
#: Most ``runs`` of a simulation.
MAX_RUNS: int

class ScenarioError(ValueError):
    """A scenario (file, text, dict or settings) that cannot be used."""

    #: The item, e.g. ``"task.horizon"``, ``"sensors[0].landmarks"``, ``"solver.max_iter"``.
    field: str
    #: What is wrong, e.g. ``"0 must be at least 1"``.
    message: str
    #: A path, ``"<text>"``, ``"<dict>"``, ``"<settings>"`` or ``"<embedded paper-car>"``.
    source: str
    #: 1-based line in a TOML source (None for dicts and settings).
    line: Optional[int]

class SolveError(ValueError):
    """A solve or simulation that could not run on a valid scenario."""

_ScenarioLike = Union["Scenario", Mapping[str, Any], str, "os.PathLike[str]"]

@final
class Scenario:
    """A validated scenario (the repository's ``docs/scenario.md``).
    ``Scenario()`` is the paper's (paper-car). Pickles as its TOML text."""

    def __init__(self) -> None: ...
    @staticmethod
    def paper_car() -> Scenario: ...
    @staticmethod
    def from_toml(source: Union[str, "os.PathLike[str]"]) -> Scenario:
        """A TOML file (a path) or TOML text (a ``str`` with a newline, an
        ``=`` or a leading ``[``). Raises ScenarioError (with the line),
        FileNotFoundError or OSError."""
    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Scenario:
        """A dict of the file's schema (tables are dicts; arrays lists,
        tuples or numpy arrays), validated as a file. Raises ScenarioError."""
    def to_dict(self) -> Dict[str, Any]:
        """The content as written (fields left out keep their defaults)."""
    def to_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def kind(self) -> str:
        """``unicycle``, ``bicycle``, ``point`` or ``double_integrator``."""
    @property
    def nx(self) -> int: ...
    @property
    def nu(self) -> int: ...
    @property
    def horizon(self) -> int: ...
    @property
    def source(self) -> str: ...
    def __eq__(self, other: object, /) -> bool: ...

@final
class Plan:
    """A plan (whatever the solver's status). Arrays are numpy copies.
    Pickles as :meth:`to_dict`."""

    @property
    def scenario(self) -> str: ...
    @property
    def model(self) -> str: ...
    @property
    def status(self) -> str:
        """As ``tlqg plan`` prints it: ``converged``, ``iteration limit reached``, ..."""
    @property
    def status_kind(self) -> str:
        """``converged``, ``iteration_limit``, ``time_limit``, ``locally_infeasible``,
        ``non_finite_evaluation``, ``line_search_failed``, ``stalled``,
        ``subproblem_failed`` or ``other``."""
    @property
    def converged(self) -> bool: ...
    @property
    def objective(self) -> Objective:
        """``J`` (a float that prints to 8 significant digits)."""
    @property
    def iterations(self) -> int: ...
    @property
    def attempts(self) -> int: ...
    @property
    def restorations(self) -> int:
        """Feasibility restoration phases of the attempt that gave the plan."""
    @property
    def total_iterations(self) -> int: ...
    @property
    def solve_time(self) -> float: ...
    @property
    def timings(self) -> Dict[str, float]:
        """``total``, ``evaluation``, ``subproblem``, ``line_search`` (s)."""
    @property
    def horizon(self) -> int: ...
    @property
    def nx(self) -> int: ...
    @property
    def nu(self) -> int: ...
    @property
    def states(self) -> _FloatArray:
        """(K+1, nx)."""
    @property
    def controls(self) -> _FloatArray:
        """(K, nu)."""
    @property
    def covariances(self) -> _FloatArray:
        """(K+1, nx, nx) posterior covariances ``P+``."""
    @property
    def priors(self) -> _FloatArray:
        """(K+1, nx, nx) prior covariances ``P-``."""
    @property
    def gains(self) -> Optional[_FloatArray]:
        """(K, nu, nx) LQR gains, None if the policy could not be formed."""
    @property
    def policy_error(self) -> Optional[str]: ...
    @property
    def residuals(self) -> Dict[str, Any]:
        """``dynamics``, ``covariance``, ``goal_margin`` (float or None),
        ``control_margin`` (K,), ``keep_out_margin`` (zones, K),
        ``keep_out_segment_margin`` (zones,), ``primal_inf``, ``dual_inf``, ``compl``."""
    @property
    def history(self) -> Dict[str, _FloatArray]:
        """Per iteration: ``objective``, ``primal_inf``, ``dual_inf``, ``compl``, ``step``, ``time_s``."""
    def to_dict(self) -> Dict[str, Any]: ...
    @staticmethod
    def _from_dict(d: Mapping[str, Any]) -> Plan: ...

def plan(
    scenario: Optional[_ScenarioLike] = None,
    *,
    verbose: bool = False,
    max_iter: int = ...,
    max_time_s: float = ...,
    tol_primal: float = ...,
    tol_dual: float = ...,
    tol_compl: float = ...,
    multistart: bool = ...,
    second_order_correction: bool = ...,
) -> Plan:
    """Plans one scenario (default paper-car); the keyword arguments set
    ``[solver]`` fields, validated as in a file (ScenarioError)."""

def plan_many(
    scenarios: Iterable[_ScenarioLike],
    threads: Optional[int] = None,
    *,
    max_iter: int = ...,
    max_time_s: float = ...,
    tol_primal: float = ...,
    tol_dual: float = ...,
    tol_compl: float = ...,
    multistart: bool = ...,
    second_order_correction: bool = ...,
) -> List[Plan]:
    """Plans in parallel on ``threads`` threads (default: one per core)
    with the GIL released; the same plans as :func:`plan`, in order."""

def simulate(
    scenario: Optional[_ScenarioLike] = None,
    plan: Optional[Plan] = None,
    *,
    runs: Optional[int] = None,
    seed: Optional[int] = None,
    trajectories: bool = False,
    threads: Optional[int] = None,
) -> Dict[str, Any]:
    """Monte Carlo of the closed loop (planning first unless ``plan`` is
    given: a Plan of this scenario, whose model kind, horizon and start are
    checked; SolveError otherwise): ``tlqg simulate``'s statistics, ``costs``
    and ``max_deviations`` per run, the ``plan``; with ``trajectories=True``
    also ``true_states`` (runs, K+1, nx), ``estimates`` (runs, K+1, nx),
    ``estimate_covariances`` (runs, K+1, nx, nx), ``controls`` (runs, K, nu),
    ``reached_goal``, ``entered_keep_out``, ``terminal_distance``,
    ``rms_error`` and ``replans`` per run."""
