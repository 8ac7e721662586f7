"""The search's state: what a checkpoint holds (`mjvault.optimize.checkpoint`)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjvault.core.controls import Poly6Torques
from mjvault.optimize.cmaes import CMAES
from mjvault.optimize.history import HistoryRow
from mjvault.optimize.phases import Phase
from mjvault.optimize.polish import Candidates

# A screen that lost the seed's vault: no feasible vault, and the least penalised one
# of its last generation misses a constraint by its whole bound or more (a vault that
# never releases counts 1).
LOST_VIOLATION = 1.0


@dataclasses.dataclass
class Run:
    """One CMA-ES run and the best points it has seen."""

    es: CMAES
    best_x: np.ndarray
    start: int = 0  # the tracker seed (0-based) it searches from
    start_x: np.ndarray | None = None
    best_f: float = math.inf
    last_violation: float = math.inf  # of the last generation's least penalised vault
    best_feasible_x: np.ndarray | None = None
    best_feasible_h: float = -math.inf
    # Relaxed penalty (a lost screen searched again): allowance at the start, and the
    # run's evaluation count at which it has shrunk to zero.
    allowance0: float = 0.0
    relax_evaluations: int = 0
    # The highest distinct near-feasible vaults: further starts for the polish.
    candidates: Candidates = dataclasses.field(default_factory=Candidates)
    # The run found no feasible vault in its budget and was given `evaluations` more.
    extended: bool = False

    def allowance(self) -> float:
        """The summed violation ranked free now: allowance0 shrinking as (1 − k/K)²."""
        k = self.es.evaluations
        if k >= self.relax_evaluations:
            return 0.0
        return self.allowance0 * (1.0 - k / self.relax_evaluations) ** 2

    @property
    def lost(self) -> bool:
        """No feasible vault, and where the population is now is far from feasible."""
        return self.best_feasible_x is None and self.last_violation >= LOST_VIOLATION


def best_screen(runs) -> Run:
    """The screened start to continue: highest feasible vault, else least penalised."""
    feasible = [r for r in runs if r.best_feasible_x is not None]
    if feasible:
        return max(feasible, key=lambda r: r.best_feasible_h)
    return min(runs, key=lambda r: r.best_f)


@dataclasses.dataclass
class SearchState:
    digest: str  # of the job (and initial guess): a checkpoint resumes only its own
    phase: Phase = Phase.SEED
    # The tracker seed (0-based) in its SEED and SCREEN phases; once its screen has
    # ended, the number of seeds screened.
    start: int = 0
    run: Run | None = None  # the CMA-ES run in progress
    screened: list[Run] = dataclasses.field(default_factory=list)  # finished screens
    seed_torques: Poly6Torques | None = None
    # The first open-loop run that ended without a feasible vault, while further
    # seeds are tried (polished if none of them finds one).
    failed: Run | None = None
    # The best feasible vault over everything so far (open loop, then polished).
    best_feasible_x: np.ndarray | None = None
    best_feasible_h: float = -math.inf
    best_feasible_violation: float = math.nan
    polish_starts: tuple[np.ndarray, ...] = ()  # the polish's starts, once chosen
    # The polish's results (height, x, violation), highest first, the CMA-ES best among
    # them; the direct solves start from these.
    polished: tuple = ()
    direct: tuple = ()  # the direct solves' outcomes (mjvault.optimize.direct.Outcome)
    # With controls = "free": (outcome, free.FreeSpace, poly6 height) of the free solve.
    free: tuple = ()
    # With pull: (outcome, path, seconds) of `exact.solve_pulled` from the free answer
    # (the path without its knots).
    pull: tuple = ()
    evaluations: int = 0
    wall_s: float = 0.0
    history: list[HistoryRow] = dataclasses.field(default_factory=list)
