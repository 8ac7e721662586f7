"""Optimisation jobs: scenario + bounds + optimiser settings, loaded from TOML.

A job file is a scenario file (`[scenario]`, see mjvault.io.config) with two more tables:

    [optimizer]          # Settings fields; unknown keys are errors
    seed = 1
    workers = 2

    [bounds]             # constraints.Bounds fields; false switches an optional bound off
    shoulder_power_W = false

In a muscle job (`[scenario] actuators = "muscle"`) the shoulder and hip torque and
power bounds are off unless the file sets them (MUSCLE_FREE_BOUNDS).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import math
import numbers

from mjvault.core.scenario import BENCHMARK, Scenario
from mjvault.io.config import ConfigError, read_toml, scenario_from_table
from mjvault.optimize.constraints import Bounds

SECTIONS = ("scenario", "optimizer", "bounds")
_OPTIONAL_BOUNDS = ("shoulder_power_W", "hip_power_W", "hand_power_W", "takeoff_energy_excess_J",
                    "shoulder_torque_Nm", "hip_torque_Nm")


METHODS = ("single_shooting", "direct")
DIRECT_SOLVERS = ("slsqp", "ipopt")
DIRECT_FROM = ("polish", "search")
DIRECT_DERIVATIVES = ("differences", "exact")
DIRECT_TIGHTEN = ("grid", "two-phase")
CONTROLS = ("poly6", "free")
# Off by default in a muscle job (scenario.actuators = "muscle"), unless its file sets them.
MUSCLE_FREE_BOUNDS = ("shoulder_torque_Nm", "hip_torque_Nm", "shoulder_power_W", "hip_power_W")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Optimiser settings. Budgets count vault simulations."""

    seed: int = 1
    workers: int = 2
    popsize: int = 32
    starts: int = 1  # independent seeds, each screened by a short open-loop CMA-ES
    restarts: int = 2  # further seeds, one at a time, if the search finds no feasible vault
    seed_evaluations: int = 2000  # per start: feedback-tracker phase (a complete vault)
    seed_sigma0: float = 0.6
    screen_evaluations: int = 1000  # per start: open-loop CMA-ES from the fitted seed
    evaluations: int = 4000  # the best screened start continues for this many more
    sigma0: float = 0.15  # in units of each joint's torque bound
    basis_duration_s: float = 1.0  # Chebyshev nodes of the torque basis span [0, this]
    penalty_m: float = 30.0  # metres of height per unit of normalised violation
    polish_starts: int = 4  # the best feasible vault and the highest near-feasible ones
    slsqp_iterations: int = 60  # per SLSQP run of a polish
    slsqp_rounds: int = 4  # SLSQP runs per start, each from the last one's improvement
    slsqp_evaluations: int = 1200  # per polish start
    # "single_shooting": the result is the polish's. "direct": the polish's best
    # results then start a direct multiple-shooting solve each (mjvault.optimize.direct).
    method: str = "single_shooting"
    direct_starts: int = 2  # the best feasible vault and the next distinct polish results
    direct_interval_steps: int = 20  # simulator steps per shooting interval
    direct_iterations: int = 600  # solver iterations per direct solve, at most
    # The direct solve's NLP solver: "slsqp" (scipy) or "ipopt" (interior point,
    # through CasADi: `pip install ".[ipopt]"`); docs/notes/direct-method.md measures
    # one against the other.
    direct_solver: str = "slsqp"
    # Wall seconds per direct solve, at most (0: no limit). A limit makes the result
    # depend on the machine's speed: off by default, so that a job is reproducible.
    direct_seconds: float = 0.0
    # Where the direct solves start: "polish", the polish's best distinct results; or
    # "search", the open-loop search's own starts (its best feasible vault, the best
    # vault of every other tracker seed's screen, then the continued run's highest
    # distinct candidates), the polish skipped. docs/notes/direct-method.md ("Where the
    # direct answers come from", "Seeds 111–120").
    direct_from: str = "polish"
    # Relax and tighten (0: off): each direct solve first solves the job with the hand
    # bound narrowing to this value at release instead of bounds.hand_torque_release_Nm,
    # then the job itself from that answer. docs/notes/direct-method.md ("Relaxing the
    # hand narrowing and tightening it again").
    direct_relax_hand_Nm: float = 0.0
    # Independent searches (1: one): the whole optimisation (search, polish or direct
    # solves) run again from further seeds derived from `seed` (`search_seed`), the
    # result the best of them. docs/notes/direct-method.md ("Independent searches").
    searches: int = 1
    # The direct method's transcription: "differences", multiple shooting on the
    # simulator with difference Jacobians (mjvault.optimize.direct); "exact", one RK4
    # step an interval in CasADi with exact first and second derivatives and IPOPT
    # (mjvault.optimize.exact; needs casadi). With "exact", direct_iterations bounds a
    # start's IPOPT iterations over all its stages, and direct_solver and
    # direct_interval_steps do not apply.
    direct_derivatives: str = "differences"
    # How the exact transcription tightens the relaxed answer: "grid", in rounds on the
    # simulator's grid; "two-phase", first in the two-phase transcription (cheaper,
    # and measured lower: docs/notes/direct-method.md).
    direct_tighten: str = "grid"
    # The result's control space: "poly6", the thesis' 21 coefficients; "free", torques
    # piecewise linear between knots every free_step_s (a whole number of steps), solved
    # after the direct phase from its poly6 optimum (or, where none is feasible, the
    # direct answer nearest to it: search.free_start; mjvault.optimize.exact.solve_free;
    # needs method = "direct" with direct_derivatives = "exact"). Free controls
    # approximate any poly6 profile to O(free_step_s²), so their optimum says what the
    # poly6 format gives up (up to that); result.json gives both and the gap (`free`).
    controls: str = "poly6"
    free_step_s: float = 0.05
    # After the free solve (run for controls = "poly6" too where this is true), its
    # answer pulled into the poly6 subspace (mjvault.optimize.exact.solve_pulled): the
    # poly6 vault it ends at competes with the direct phase's for the poly6 optimum
    # (needs the exact direct method). The direct phase's starts all reach one optimum
    # of the benchmark, a local one: the pull reaches a higher one
    # (docs/notes/direct-method.md).
    pull: bool = False

    @property
    def direct_from_search(self) -> bool:
        """The direct solves start from the open-loop search's starts; no polish runs."""
        return self.method == "direct" and self.direct_from == "search"

    def __post_init__(self):
        ints = ("seed", "workers", "popsize", "starts", "restarts", "seed_evaluations",
                "screen_evaluations", "evaluations", "polish_starts", "slsqp_iterations",
                "slsqp_rounds", "slsqp_evaluations", "direct_starts", "direct_interval_steps",
                "direct_iterations", "searches")
        if self.method not in METHODS:
            raise ConfigError("optimizer.method",
                              f"must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.direct_solver not in DIRECT_SOLVERS:
            raise ConfigError("optimizer.direct_solver",
                              f"must be one of {', '.join(DIRECT_SOLVERS)}, "
                              f"got {self.direct_solver!r}")
        if self.direct_solver == "ipopt" and importlib.util.find_spec("casadi") is None:
            raise ConfigError("optimizer.direct_solver",
                              '"ipopt" needs casadi, which is not installed '
                              '(pip install "mjvault[ipopt]", or casadi itself)')
        if self.direct_from not in DIRECT_FROM:
            raise ConfigError("optimizer.direct_from",
                              f"must be one of {', '.join(DIRECT_FROM)}, "
                              f"got {self.direct_from!r}")
        for name, allowed in (("direct_derivatives", DIRECT_DERIVATIVES),
                              ("direct_tighten", DIRECT_TIGHTEN), ("controls", CONTROLS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"optimizer.{name}", f"must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, name)!r}")
        if self.direct_derivatives == "exact" and importlib.util.find_spec("casadi") is None:
            raise ConfigError("optimizer.direct_derivatives",
                              '"exact" needs casadi, which is not installed '
                              '(pip install "mjvault[ipopt]", or casadi itself)')
        if not isinstance(self.pull, bool):
            raise ConfigError("optimizer.pull", f"must be true or false, got {self.pull!r}")
        for f in dataclasses.fields(self):
            if f.name in ("method", "direct_solver", "direct_from", "direct_derivatives",
                          "direct_tighten", "controls", "pull"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigError(f"optimizer.{f.name}", f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"optimizer.{f.name}", f"must be finite, got {value!r}")
            if f.name in ints:
                if int(value) != value:
                    raise ConfigError(f"optimizer.{f.name}", f"must be an integer, got {value!r}")
                object.__setattr__(self, f.name, int(value))
        for name, lo in (("workers", 1), ("popsize", 4), ("starts", 1), ("restarts", 0),
                         ("seed_evaluations", 1),
                         ("screen_evaluations", 1), ("evaluations", 0), ("slsqp_iterations", 0),
                         ("polish_starts", 1), ("slsqp_rounds", 1), ("slsqp_evaluations", 1),
                         ("seed", 0), ("direct_starts", 1), ("direct_interval_steps", 1),
                         ("direct_iterations", 0), ("searches", 1)):
            if getattr(self, name) < lo:
                raise ConfigError(f"optimizer.{name}", f"must be ≥ {lo}, got {getattr(self, name)}")
        if self.direct_relax_hand_Nm < 0:
            raise ConfigError("optimizer.direct_relax_hand_Nm",
                              f"must be zero (off) or more, got {self.direct_relax_hand_Nm}")
        if self.direct_seconds < 0:
            raise ConfigError("optimizer.direct_seconds",
                              f"must be zero (no limit) or more, got {self.direct_seconds}")
        if self.controls == "free" and not (self.method == "direct"
                                            and self.direct_derivatives == "exact"):
            raise ConfigError("optimizer.controls", '"free" needs method = "direct" with '
                              'direct_derivatives = "exact"')
        if self.pull and not (self.method == "direct" and self.direct_derivatives == "exact"):
            raise ConfigError("optimizer.pull", 'true needs method = "direct" with '
                              'direct_derivatives = "exact"')
        for name in ("seed_sigma0", "sigma0", "basis_duration_s", "penalty_m", "free_step_s"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"optimizer.{name}", f"must be positive, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class Job:
    scenario: Scenario = BENCHMARK
    settings: Settings = Settings()
    bounds: Bounds = Bounds()

    def replace_settings(self, **changes) -> Job:
        return dataclasses.replace(self, settings=dataclasses.replace(self.settings, **changes))

    def as_dict(self) -> dict:
        return {
            "scenario": dataclasses.asdict(self.scenario),
            "optimizer": dataclasses.asdict(self.settings),
            "bounds": dataclasses.asdict(self.bounds),
        }

    def identity_dict(self) -> dict:
        """`as_dict` without the settings that cannot touch this job's result: a
        torque-actuated job's muscle settings, the grip where it is the thesis'
        hinge, a single-shooting job's direct solver, and direct solves started from
        the polish, the relaxed stage when off and one search (so the digests and sweep
        identities of those jobs stay what they were before the muscles, the clamped
        grip, IPOPT, `direct_from`, `direct_relax_hand_Nm` and `searches`)."""
        d = self.as_dict()
        if self.scenario.actuators == "torque":
            for key in ("actuators", "muscle_strength"):
                d["scenario"].pop(key)
        if self.scenario.grip == "hinge":
            d["scenario"].pop("grip")
        if self.scenario.grip != "spring":
            d["scenario"].pop("grip_stiffness_Nm_per_rad")
        if self.settings.method == "single_shooting":
            d["optimizer"].pop("direct_solver")  # (added after the sweeps' identities)
        if not self.settings.direct_from_search:
            d["optimizer"].pop("direct_from")
        if not self.settings.direct_relax_hand_Nm:
            d["optimizer"].pop("direct_relax_hand_Nm")  # (added after direct_from)
        if self.settings.searches == 1:
            d["optimizer"].pop("searches")  # (added after direct_relax_hand_Nm)
        if self.settings.direct_derivatives == "differences":
            d["optimizer"].pop("direct_derivatives")  # (added after searches)
            d["optimizer"].pop("direct_tighten")
        if self.settings.controls == "poly6" and not self.settings.pull:
            d["optimizer"].pop("controls")  # (added after direct_derivatives)
            d["optimizer"].pop("free_step_s")
        if not self.settings.pull:
            d["optimizer"].pop("pull")  # (added after controls)
        return d

    def digest(self, *, ignore=("workers",)) -> str:
        """Hash of everything that determines the result (workers do not)."""
        d = self.identity_dict()
        for key in ignore:
            d["optimizer"].pop(key, None)
        if self.settings.method == "single_shooting":
            # The direct method's settings do not touch a single-shooting result (and
            # the digests of single-shooting jobs stay what they were before it).
            for key in [k for k in d["optimizer"] if k == "method" or k.startswith("direct_")]:
                d["optimizer"].pop(key)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_job(path) -> Job:
    doc = read_toml(path, allowed_sections=SECTIONS)
    scenario = scenario_from_table(doc.get("scenario", {}), path=path)
    settings = _dataclass_from_table(Settings, doc.get("optimizer", {}), "optimizer", path)
    bounds_table = dict(doc.get("bounds", {}))
    if scenario.actuators == "muscle":
        # The muscles limit the shoulder and hip torques and powers themselves: the
        # thesis' bounds on them apply only where the file sets them.
        for key in MUSCLE_FREE_BOUNDS:
            bounds_table.setdefault(key, False)
    for key, value in list(bounds_table.items()):
        if value is False:
            if key not in _OPTIONAL_BOUNDS:
                raise ConfigError(f"bounds.{key}", "only the power, take-off energy and shoulder "
                                  "and hip torque bounds can be switched off", path=path)
            bounds_table[key] = None
    bounds = _dataclass_from_table(Bounds, bounds_table, "bounds", path)
    _check_bounds(bounds, path)
    if scenario.actuators == "torque":
        for key in ("shoulder_torque_Nm", "hip_torque_Nm"):
            if getattr(bounds, key) is None:
                raise ConfigError(f"bounds.{key}", "a torque-actuated vaulter needs this bound "
                                  "(only muscles, scenario.actuators = \"muscle\", limit "
                                  "themselves)", path=path)
    relax = settings.direct_relax_hand_Nm
    if relax and not bounds.hand_torque_release_Nm < relax <= bounds.hand_torque_Nm:
        raise ConfigError("optimizer.direct_relax_hand_Nm",
                          f"must lie above bounds.hand_torque_release_Nm "
                          f"({bounds.hand_torque_release_Nm:g}) and not above "
                          f"bounds.hand_torque_Nm ({bounds.hand_torque_Nm:g}), got {relax:g}",
                          path=path)
    if settings.method == "direct" and settings.direct_derivatives == "exact":
        from mjvault.optimize import exact

        why = exact.supported(Job(scenario, settings, bounds))
        if why is not None:
            raise ConfigError("optimizer.direct_derivatives",
                              f'"exact" {why}; use "differences" for this job', path=path)
    steps = settings.free_step_s / scenario.timestep_s
    if (settings.controls == "free" or settings.pull) and abs(steps - round(steps)) > 1e-9:
        raise ConfigError("optimizer.free_step_s",
                          f"must be a whole number of steps of scenario.timestep_s "
                          f"({scenario.timestep_s:g} s), got {settings.free_step_s:g}", path=path)
    return Job(scenario, settings, bounds)


def _dataclass_from_table(cls, table, section, path):
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise ConfigError(f"{section}.{key}", "unknown key", path=path)
    try:
        return cls(**table)
    except ConfigError as exc:
        raise ConfigError(exc.field, exc.message, path=path) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(section, str(exc), path=path) from None


def _check_bounds(bounds: Bounds, path):
    for f in dataclasses.fields(bounds):
        value = getattr(bounds, f.name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise ConfigError(f"bounds.{f.name}", f"must be a finite number, got {value!r}", path=path)
        if f.name.endswith(("_Nm", "_W")) and value <= 0:
            raise ConfigError(f"bounds.{f.name}", f"must be positive, got {value!r}", path=path)
        if f.name.endswith("_J") and value < 0:
            raise ConfigError(f"bounds.{f.name}", f"must be zero or more, got {value!r}", path=path)
    if bounds.shoulder_min_rad >= bounds.shoulder_max_rad:
        raise ConfigError("bounds.shoulder_min_rad", "must be below shoulder_max_rad", path=path)
    if bounds.hip_min_rad >= bounds.hip_max_rad:
        raise ConfigError("bounds.hip_min_rad", "must be below hip_max_rad", path=path)
    if bounds.bar_x_min_m >= bounds.bar_x_max_m:
        raise ConfigError("bounds.bar_x_min_m", "must be below bar_x_max_m", path=path)
