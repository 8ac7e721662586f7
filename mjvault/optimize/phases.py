"""The phases of the search and every transition between them, in one pure function.

    SEED → SCREEN ─┬→ SEED       the next of the first `starts` seeds
                   └→ CMAES      the best screen goes on (its start again, relaxed, if
                                 its population lost the seed's vault)
    CMAES ─┬→ SLSQP              a feasible vault was found
           ├→ CMAES              none: the same run, `evaluations` longer (once)
           └→ SEED | SLSQP       still none: a further seed (`restarts`), else the
                                 polish of the first run that failed
    SCREEN of a further seed ─→ CMAES (it kept its vault) | SEED (it lost it) | SLSQP
                                 (it lost it and none is left: the first failed run)
    SLSQP → DONE, or → DIRECT → DONE with method = "direct" (→ FREE → DONE with
                                 controls = "free"; → FREE → PULL → DONE with pull)

`next_phase(ended, settings)` says, when a phase has ended, which phase comes next and
which CMA-ES run it works on. It reads only the facts in `Ended` (taken from the search
state by `mjvault.optimize.search`) and the job's settings; applying its answer to the
state is the search's business. The module docstring of `mjvault.optimize.search` says
why each path exists.
"""

from __future__ import annotations

import dataclasses
import enum

from mjvault.optimize.job import Settings


class Phase(enum.StrEnum):
    SEED = "seed"  # CMA-ES over a feedback tracker, for one start's seed vault
    SCREEN = "screen"  # a short open-loop CMA-ES run from that seed
    CMAES = "cmaes"  # the best screened run continues
    SLSQP = "slsqp"  # the polish, then the choice of the result
    DIRECT = "direct"  # direct multiple shooting from the polish's best results
    FREE = "free"  # free controls from the direct phase's poly6 optimum (`search.free_start`)
    PULL = "pull"  # the free answer pulled into poly6 (`exact.solve_pulled`)
    DONE = "done"


class RunChoice(enum.Enum):
    """Which CMA-ES run the next phase works on."""

    NEW = "new"  # a new run, made when the phase begins
    CURRENT = "current"  # the run that has just ended goes on
    EXTENDED = "extended"  # the same, given `evaluations` more (once)
    BEST_SCREEN = "best screen"  # the best of the screened runs (`state.best_screen`)
    RELAXED = "relaxed"  # the best screen's start, searched again closer and relaxed
    FAILED = "failed"  # the first open-loop run that ended without a feasible vault


@dataclasses.dataclass(frozen=True)
class Ended:
    """What the transitions depend on, read off the search when `phase` has ended."""

    phase: Phase
    starts_done: int = 0  # tracker seeds whose screen has ended (this one included)
    feasible: bool = False  # the open-loop search has found a feasible vault
    lost: bool = False  # the run that has just ended lost its seed's vault (`Run.lost`)
    best_lost: bool = False  # the best screened run lost its seed's vault
    extended: bool = False  # the run that has just ended was already given more
    restarting: bool = False  # an earlier open-loop run ended without a feasible vault


@dataclasses.dataclass(frozen=True)
class Transition:
    phase: Phase
    run: RunChoice
    # The run that has just ended is the first to end without a feasible vault: the
    # polish starts from it if no further seed finds one.
    remember_failed: bool = False


def next_phase(ended: Ended, settings: Settings) -> Transition:
    """The phase after `ended.phase`, and the run it works on."""
    may_restart = ended.starts_done < settings.starts + settings.restarts
    match ended.phase:
        case Phase.SEED:
            return Transition(Phase.SCREEN, RunChoice.NEW)
        case Phase.SCREEN if ended.restarting:
            # A further seed's screen: continue it if it kept its vault, else the next
            # seed, else the polish of the first failed run, as without further seeds.
            if not ended.lost:
                return Transition(Phase.CMAES, RunChoice.CURRENT)
            if may_restart:
                return Transition(Phase.SEED, RunChoice.NEW)
            return Transition(Phase.SLSQP, RunChoice.FAILED)
        case Phase.SCREEN:
            # One of the first `starts`: the next start, else continue the best screen,
            # searched again relaxed if its population lost the seed's vault.
            if ended.starts_done < settings.starts:
                return Transition(Phase.SEED, RunChoice.NEW)
            return Transition(Phase.CMAES,
                              RunChoice.RELAXED if ended.best_lost else RunChoice.BEST_SCREEN)
        case Phase.CMAES:
            if ended.feasible:
                return Transition(Phase.SLSQP, RunChoice.CURRENT)
            if not ended.extended:
                return Transition(Phase.CMAES, RunChoice.EXTENDED)
            # Still none: a further seed; if none is left, the polish of the first run
            # that failed (the least penalised vault, brought inside first).
            first = not ended.restarting
            if may_restart:
                return Transition(Phase.SEED, RunChoice.NEW, remember_failed=first)
            return Transition(Phase.SLSQP, RunChoice.FAILED, remember_failed=first)
        case Phase.SLSQP if settings.method == "direct":
            return Transition(Phase.DIRECT, RunChoice.CURRENT)
        case Phase.DIRECT if settings.controls == "free" or settings.pull:
            return Transition(Phase.FREE, RunChoice.CURRENT)
        case Phase.FREE if settings.pull:
            return Transition(Phase.PULL, RunChoice.CURRENT)
        case Phase.SLSQP | Phase.DIRECT | Phase.FREE | Phase.PULL:
            return Transition(Phase.DONE, RunChoice.CURRENT)
    raise ValueError(f"no phase follows {ended.phase!r}")
