"""auv-lmpc: Lyapunov-based model predictive control for trajectory tracking of AUVs.

Data flow (the package mirrors the block diagram)::

    vehicle (model, TOML)  ──►  reference (curve → feasible x_d, tau_R)
          │                          │
          ▼                          ▼
    controllers: backstepping h(x), V(x)  ──►  LMPC (OCP + contraction, fallback)
          │
          ▼
    simulation: plant (DOP853, disturbances) ◄─► controller, sampled, ZOH
          │
          ▼
    results / metrics / plots  ──►  CLI (auv-lmpc run, scenarios)

The Python API (``docs/api.md``) is the names below: ``import auv_lmpc as al``.

Examples
--------
>>> import auv_lmpc as al
>>> sc = al.load_scenario("case1").replace(**{"controller.horizon": 5, "duration": 1.0})
>>> res = al.run(sc)
>>> round(float(res.time[-1]), 6), res.metrics["thrust_limit_violations"]
(1.0, 0)

Importing the package changes no global state: no matplotlib backend is selected, no
warnings filter or logging handler is installed. Library code logs through the
``auv_lmpc`` logger (``logging.getLogger("auv_lmpc")``).
"""

from auv_lmpc.allocation import Allocation, ThrustAllocator
from auv_lmpc.certified_region import certify_region
from auv_lmpc.certify import CertifySettings, certify_scenario
from auv_lmpc.controllers.base import (
    Controller,
    ControlStep,
    DisturbanceError,
    Prediction,
    StepStatus,
)
from auv_lmpc.feasibility import (
    ActuationError,
    FeasibilityReport,
    InfeasibleReferenceError,
    check_reference,
)
from auv_lmpc.level_sets import BacksteppingLevelSets, scenario_level_sets
from auv_lmpc.limits import InputLimits
from auv_lmpc.output_folder import OutputFolderError
from auv_lmpc.plant import integrate_hold
from auv_lmpc.rate_tube import TubeSettings, tube_certificate
from auv_lmpc.roa_certificate import CertifiedLevel
from auv_lmpc.run_result import RunResult, load_run, run
from auv_lmpc.sampled_proof import ProofSettings, prove_sampled
from auv_lmpc.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario
from auv_lmpc.simulation import SimulationResult, simulate
from auv_lmpc.vehicle import VehicleParams, load_vehicle

__version__ = "0.1.0"
"""The package version (the one in ``pyproject.toml``)."""

__all__ = [
    "ActuationError",
    "Allocation",
    "BacksteppingLevelSets",
    "CertifiedLevel",
    "CertifySettings",
    "DisturbanceError",
    "FeasibilityReport",
    "InfeasibleReferenceError",
    "ThrustAllocator",
    "TubeSettings",
    "certify_region",
    "certify_scenario",
    "check_reference",
    "ControlStep",
    "Controller",
    "InputLimits",
    "OutputFolderError",
    "Prediction",
    "ProofSettings",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "StepStatus",
    "VehicleParams",
    "__version__",
    "builtin_scenarios",
    "integrate_hold",
    "load_run",
    "load_scenario",
    "load_vehicle",
    "prove_sampled",
    "run",
    "scenario_level_sets",
    "simulate",
    "tube_certificate",
]
