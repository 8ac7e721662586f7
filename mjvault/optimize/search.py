"""The optimisation of the 21 torque coefficients: seed → CMA-ES → SLSQP.

1. **Seed** (no hand-made guess): CMA-ES over a saturating PD tracker's joint-angle
   references and an open-loop hand torque (`mjvault.optimize.seed.Tracker`), scored like
   the real problem. Its best vault's applied torques, fitted to poly6, start phase 2.
2. **CMA-ES** (pycma) on the open-loop poly6 torques in the node basis
   (`basis.NodeBasis`), constraints by a penalty of `penalty_m` metres per unit of
   summed normalised violation, which ranks feasible vaults by height. With
   `starts` > 1, phases 1–2 run from several seeds for `screen_evaluations` each and
   the best screened run continues for `evaluations` more. If no screen found a
   feasible vault and the best vault of its last generation misses a constraint by
   its whole bound, the population has lost the seed's vault: not vaulting at all
   (a pole that straightens at once) keeps every torque and power bound, so a seed
   far outside the bounds can rank below it. That start is then searched again,
   closer (sigma0 / 3) and with a relaxed penalty (ε-constrained): summed violations
   up to the seed's own are free at first, and the allowance shrinks to zero over
   the first half of the budget, so real vaults stay ahead until they are pulled
   inside the bounds. A run that ends its budget without any feasible vault goes on
   for `evaluations` more, once. If it still has none, up to `restarts` further seeds
   are tried, one at a time (off the benchmark the tracker, or the open-loop fit of
   its vault, often fails for one seed and not for another: docs/RESULTS.md). A
   further seed whose screen keeps its vault continues for `evaluations` more (and,
   without a feasible vault, once more); one that loses it gives way to the next. If
   none finds a feasible vault, the polish starts from the first run, exactly as
   without them.
3. **SLSQP** (scipy) polishing (`mjvault.optimize.polish`), with forward-difference
   gradients and the instant-by-instant constraints sampled row by row, from
   `polish_starts` starts: the best feasible vault (the least penalised one if CMA-ES
   found none) and the highest distinct vaults within `slsqp.RESTORE_VIOLATION` of
   feasible that the CMA-ES run saw. Each start runs whole in one worker. SLSQP climbs
   far but stops outside the thin feasible set; the highest points it visited are
   projected back inside (`slsqp.restore_feasibility`) and SLSQP starts again from
   the best (`slsqp.slsqp_polish`). Every point is judged by the maxima over the whole
   vault; the result is the highest vault found whose height is converged at the step
   (`polish.converged_best`).
4. **Direct** (`method = "direct"`, `mjvault.optimize.direct`): multiple-shooting
   solves from the polish's best distinct results, or (`direct_from = "search"`) from
   the starts the polish would have had, the polish skipped; every answer simulated
   again by single shooting, the result chosen as in the polish.

The phases and every transition between them are `phases.next_phase`; this module runs
each phase and applies the transitions to the state (`state.SearchState`).
`optimize(job)` is a plain function (job in, result out). Populations and polish starts
are evaluated in worker processes (`workers.Workers`); the result does not depend on
their number. With `out_dir` every generation is checkpointed atomically
(`checkpoint`) and `resume=True` continues a killed run to the same result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time

import numpy as np
import threadpoolctl

from mjvault.core.controls import Poly6Torques
from mjvault.core.result import VaultResult
from mjvault.optimize import (
    checkpoint,
    cmaes,
    direct,
    free,
    history,
    levels,
    polish,
    problem,
    slsqp,
)
from mjvault.optimize.history import HistoryRow
from mjvault.optimize.job import Job
from mjvault.optimize.phases import Ended, Phase, RunChoice, Transition, next_phase
from mjvault.optimize.seed import fit_poly6
from mjvault.optimize.state import Run, SearchState, best_screen
from mjvault.optimize.workers import Workers

# A screen that lost the seed's vault (`state.Run.lost`) is searched again from its
# seed, at _FALLBACK_SIGMA × sigma0, with a relaxed penalty: an allowance of the
# seed's summed violation, shrinking as (1 − k/K)² to zero at K = screen_evaluations +
# _RELAX_FRACTION × evaluations (k: the run's evaluations).
_FALLBACK_SIGMA = 1.0 / 3.0
_RELAX_FRACTION = 0.5
# Direct solves start from polish results that differ by at least this in some node
# coordinate (a fraction of a torque bound).
_DIRECT_DISTINCT = 1e-3
# The progress plan counts a direct solver iteration (one Jacobian of the transcription
# by differences, 53 points for poly6) as this many vault simulations: measured on the
# benchmark, two workers make about 5.5 IPOPT iterations or 300 vaults a second. The plan
# holds every solve's whole iteration budget, so with the direct method the ETA is an
# upper bound (solves that converge end sooner).
DIRECT_ITERATION_VAULTS = 50
# With exact derivatives (`direct_derivatives = "exact"`) an IPOPT iteration (the
# exact Hessian of the Lagrangian on the workers' threads, compiled steps) takes about
# 0.2-0.3 s, the time of ~120 vaults on two workers, and a benchmark start converges in
# 200-300 iterations of its `direct_iterations`: the plan counts EXACT_PLAN_ITERATIONS
# a start (at most the budget), and grows with the iterations where a start needs more.
EXACT_ITERATION_VAULTS = 120
EXACT_PLAN_ITERATIONS = 300
# The free solve after the direct phase (controls = "free"): its grid rounds from the
# poly6 optimum, planned at this many iterations; the pull after it (pull = true):
# its free solves and the poly6 solve, at this many (the benchmark's: 181 and 192).
FREE_PLAN_ITERATIONS = 200
PULL_PLAN_ITERATIONS = 400


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """The optimum: its torques, score, vault and step check, and how it was found."""

    torques: Poly6Torques | free.NodeTorques  # free with controls = "free" (`free`)
    height_m: float
    feasible: bool
    max_violation: float
    constraints: dict[str, float]  # name → normalised g (≤ 0 satisfied)
    evaluations: int  # vaults simulated by the search
    wall_s: float
    seed: int
    vault: VaultResult = dataclasses.field(repr=False)  # the optimum's vault
    step_check: problem.StepCheck  # the optimum at a quarter of the step
    history: tuple[HistoryRow, ...] = dataclasses.field(repr=False)
    # The points (node basis) the polish started from, in order; with
    # slsqp_iterations = 0, those it would have started from.
    polish_starts: tuple[np.ndarray, ...] = dataclasses.field(repr=False, compare=False)
    # With method = "direct": each direct solve, in start order.
    direct: tuple[direct.Outcome, ...] = dataclasses.field(default=(), repr=False, compare=False)
    # With `searches` > 1: each search's own result, in order (`SearchSummary`).
    searches: tuple = dataclasses.field(default=(), repr=False, compare=False)
    # With controls = "free": (outcome, free.FreeSpace, the poly6 optimum's height) of
    # the free solve; the result is its answer where that is feasible and converged at
    # the step (`free_answer`; then torques is a free.NodeTorques).
    free: tuple = dataclasses.field(default=(), repr=False, compare=False)
    # With pull: (outcome, path, seconds) of the pull from the free answer
    # (`exact.solve_pulled`; the path's records without their knots); its poly6 vault
    # is the result where it is the highest feasible one converged at the step.
    pull: tuple = dataclasses.field(default=(), repr=False, compare=False)

    @property
    def levels(self) -> levels.Levels:
        """The levels the direct solves converged to (`mjvault.optimize.levels`)."""
        return levels.levels(self.direct)

    @property
    def stop_reason(self) -> str:
        return self.vault.stop_reason

    @property
    def release_time_s(self) -> float:
        return self.vault.release_time_s

    @property
    def apex_x_m(self) -> float:
        return self.vault.apex_x_m

    @property
    def history_columns(self) -> tuple[str, ...]:
        """The fields of a history row, in the order of `history.csv`."""
        return history.COLUMNS


@dataclasses.dataclass(frozen=True)
class Status:
    """Where the search is, for a progress display: given at every CMA-ES generation
    and, during the polish and the direct solves, at least every 2 s."""

    phase: str  # seed, screen, cmaes, slsqp, direct
    # Vaults simulated so far; in the direct phase, with its solver iterations counted
    # as DIRECT_ITERATION_VAULTS vaults each.
    evaluations: int
    planned: int  # the whole optimisation's vaults as planned now (grows if it extends)
    line: str  # what is happening, one line


def planned_evaluations(job: Job) -> int:
    """The vaults of a whole optimisation without extensions or further seeds: the
    seed and screen of each start, the continued run, every polish start's budget (a
    polish can stop sooner), and with the direct method every solve's iteration budget
    in vaults (`DIRECT_ITERATION_VAULTS`; a solve can stop sooner)."""
    s = job.settings
    return (s.starts * (s.seed_evaluations + s.screen_evaluations) + s.evaluations
            + _polish_budget(s) + _direct_budget(s) + _free_budget(s))


def _free_budget(s) -> int:
    """The free solve's plan and the pull's, in vaults (0 without controls = "free" or
    pull)."""
    free_solve = s.controls == "free" or s.pull
    return ((FREE_PLAN_ITERATIONS if free_solve else 0)
            + (PULL_PLAN_ITERATIONS if s.pull else 0)) * EXACT_ITERATION_VAULTS


def _polish_budget(s) -> int:
    """Vaults of every polish start's whole budget (0 if the job has no polish)."""
    if not s.slsqp_iterations or s.direct_from_search:
        return 0
    return s.polish_starts * (s.slsqp_evaluations + 1)


def _direct_budget(s) -> int:
    """Every direct solve's iteration budget, in vaults (0 without the direct method;
    where the hand narrowing is relaxed first, two solves a start and, with IPOPT, a
    third if the second ends infeasible: `direct.solve_start`)."""
    if s.method != "direct":
        return 0
    if s.direct_derivatives == "exact":
        return s.direct_starts * _direct_plan_iterations(s) * EXACT_ITERATION_VAULTS
    stages = (2 if s.direct_solver == "slsqp" else 3) if s.direct_relax_hand_Nm else 1
    return s.direct_starts * stages * s.direct_iterations * DIRECT_ITERATION_VAULTS


def _direct_plan_iterations(s) -> int:
    """Iterations a direct start is planned to take (its budget; with exact derivatives
    its typical count within that budget)."""
    if s.direct_derivatives == "exact":
        return min(s.direct_iterations, EXACT_PLAN_ITERATIONS)
    return s.direct_iterations


def _direct_iteration_vaults(s) -> int:
    return EXACT_ITERATION_VAULTS if s.direct_derivatives == "exact" else DIRECT_ITERATION_VAULTS


def screen_vaults(state: SearchState) -> list[np.ndarray]:
    """The best vault (feasible, else the least penalised) of each screened tracker seed
    other than the one continued: the regions the search left, in screening order."""
    return [r.best_feasible_x if r.best_feasible_x is not None else r.best_x
            for r in state.screened if r is not state.run]


def direct_starts(settings, state: SearchState) -> list[np.ndarray]:
    """The direct solves' starts: the polish's results, or, with direct_from =
    "search", the search's best vault, then the best vault of every other tracker seed's
    screen (`screen_vaults`), then the continued run's other candidates; in order,
    `direct_starts` of them at most, each distinct from those before it by
    _DIRECT_DISTINCT. A search's candidates lie in the region its continued run ended
    in, and a direct solve from there can end on a lower level (seeds 117 and 120:
    7.13 and 7.49 m) where one from the other tracker seed's screen reaches the top
    (9.1092 m from both; docs/notes/direct-method.md, "Seeds 111-120")."""
    if settings.direct_from_search:
        first, rest = state.polish_starts[:1], state.polish_starts[1:]
        pool = [*first, *screen_vaults(state), *rest]
    else:
        pool = [x for _, x, _ in state.polished]
    starts: list[np.ndarray] = []
    for x in pool:
        if len(starts) < settings.direct_starts and slsqp.distinct(x, starts, _DIRECT_DISTINCT):
            starts.append(np.asarray(x, dtype=float))
    return starts


def free_answer(job: Job, free_solve: tuple) -> free.NodeTorques | None:
    """The free solve's knots (`free_solve` = (outcome, space, poly6 height), as in
    `OptimizeResult.free`) where they are the result: feasible by single shooting and
    converged at the step (their height moves less than STEP_CHECK_HEIGHT_M at a quarter
    of it), as every direct answer kept; else None, and the result is the poly6 vault.
    An optimum of the 10 ms grid can be feasible there and metres lower at a quarter
    step (docs/notes/sweep-points.md)."""
    if not free_solve:
        return None
    outcome, space = free_solve[0], free_solve[1]
    if not outcome.feasible or outcome.x is None or space is None:
        return None
    knots = space.controls(outcome.x)
    change = problem.check_step(job.scenario, knots).height_change_m
    return knots if abs(change) < problem.STEP_CHECK_HEIGHT_M else None


def free_start(state: SearchState) -> np.ndarray | None:
    """The poly6 vault (node-basis point) the free solve starts from: the best feasible
    one, else the direct answer that misses the constraints least, else the search's
    best vault. Free controls can do what poly6 does and more, so a point where the
    poly6 job ends infeasible may still vault feasibly with them
    (docs/notes/sweep-points.md)."""
    if state.best_feasible_x is not None:
        return state.best_feasible_x
    tried = [(o.max_violation, k, o.x) for k, o in enumerate(state.direct)
             if o.x is not None and math.isfinite(o.height_m)]
    if tried:
        return min(tried, key=lambda entry: entry[:2])[2]
    return state.run.best_x if state.run is not None else None


def least_violating(job: Job, state: SearchState) -> np.ndarray | None:
    """Where no vault is feasible, the result's node-basis point: of the search's best
    vault (the least penalised) and the direct answers, the one whose largest normalised
    violation by single shooting is least (the first on a tie); None without either.
    A direct answer near the bounds says more of the point than the search's vault,
    which can be one that straightens the pole at once (the 65 kg sweep point: its
    direct answers 5.63 and 7.55 m, the second 0.37 outside, where the result had been
    the search's 1.96 m vault)."""
    candidates = [state.run.best_x] if state.run is not None else []
    candidates += [o.x for o in state.direct if o.x is not None and math.isfinite(o.height_m)]
    basis = problem.node_basis(job)

    def violation(x) -> float:
        torques = basis.to_torques(np.asarray(x, dtype=float))
        e = problem.score(job.scenario, problem.vault(job.scenario, torques), job.bounds)
        return e.max_violation if math.isfinite(e.max_violation) else math.inf

    scored = [(violation(x), k) for k, x in enumerate(candidates)]
    return np.asarray(candidates[min(scored)[1]], dtype=float) if scored else None


def _answer_text(outcome) -> str:
    """A solve's answer for a progress line: its height and feasibility, or why none."""
    if not math.isfinite(outcome.height_m):
        return f"no vault ({outcome.message})"
    return f"{outcome.height_m:.3f} m ({'feasible' if outcome.feasible else 'infeasible'})"


def penalised(e: problem.Evaluation, penalty_m: float, allowance: float = 0.0) -> float:
    """Objective for CMA-ES: −height + penalty × (Σ max(g, 0) − allowance)⁺ (m; lower is better)."""
    height = e.height_m if math.isfinite(e.height_m) else 0.0
    return cmaes.penalised(-height, list(e.g.values()), penalty_m, allowance)


def optimize(job: Job, *, out_dir=None, resume: bool = False, progress=None,
             initial_torques: Poly6Torques | None = None) -> OptimizeResult:
    """Run the whole search for `job`; see the module docstring.

    progress: optional callable receiving a `Status` at every generation and at least
      every 2 s of the polish.
    initial_torques: start the open-loop phases from these torques instead of a
      feedback-tracker seed (one start; e.g. the thesis' robustness test, Fig. 24).

    With `searches` > 1 the whole optimisation runs once per search (`independent`).
    """
    if job.settings.searches > 1:
        return independent(job, out_dir=out_dir, resume=resume, progress=progress,
                           initial_torques=initial_torques)
    digest = job.digest()
    if initial_torques is not None:
        digest += "-" + hashlib.sha256(repr(initial_torques.as_vector()).encode()).hexdigest()[:8]
    # What the checkpoint says it belongs to, so that a resume against another job or
    # seed can name what differs.
    record = {"job": job.as_dict(),
              "start_torques": None if initial_torques is None else list(initial_torques.as_vector())}
    if resume:
        state = checkpoint.load(out_dir, digest, record)
    elif initial_torques is not None:
        state = SearchState(digest, phase=Phase.SCREEN, start=job.settings.starts - 1,
                            seed_torques=initial_torques)
    else:
        state = SearchState(digest)
    if initial_torques is not None:
        job = job.replace_settings(restarts=0)  # the given guess is the only start
    # One BLAS thread here and in the workers, whatever the machine's cores: the
    # result depends on the order the linear algebra sums in (workers.one_blas_thread).
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        return _optimize(job, state, out_dir, progress, record)


# Seeds of searches after the first are drawn below this, leaving room under 2**32
# for the offsets each search adds to its seed (its tracker starts and phases).
SEARCH_SEED_MODULUS = 2**30


def search_seed(seed: int, k: int) -> int:
    """The seed of search k (0-based): the job's own for the first, then one drawn from
    numpy's SeedSequence of (seed, k), so that the searches of nearby seeds differ."""
    if k == 0:
        return seed
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0] % SEARCH_SEED_MODULUS)


def search_dir(out_dir, k: int):
    """Where search k checkpoints: the run directory itself for the first (a job of one
    search is unchanged), `search-<k + 1>` in it for the others."""
    return out_dir if k == 0 else os.path.join(out_dir, f"search-{k + 1}")


@dataclasses.dataclass(frozen=True)
class SearchSummary:
    """One search's own result, as result.json lists it."""

    seed: int
    height_m: float
    feasible: bool
    max_violation: float
    converged: bool  # its height converged at the step (problem.STEP_CHECK_HEIGHT_M)
    evaluations: int
    wall_s: float
    direct_solves: int
    chosen: bool  # the optimisation's result is this search's


def _best_search(results: list[OptimizeResult]) -> int:
    """The search whose result is kept: of the feasible ones the highest converged at
    the step (`polish.converged_best`, the rule of the polish's and the direct phase's
    choice), else the least violating."""
    feasible = [k for k, r in enumerate(results) if r.feasible]
    if not feasible:
        return min(range(len(results)), key=lambda k: results[k].max_violation)
    (_, best), _ = polish.converged_best([(results[k].height_m, k) for k in feasible],
                                         lambda k: results[k].step_check.height_change_m)
    return best


def independent(job: Job, *, out_dir=None, resume: bool = False, progress=None,
                initial_torques: Poly6Torques | None = None) -> OptimizeResult:
    """`searches` whole optimisations of the job, one after another, search k with
    seed `search_seed(seed, k)` and its checkpoint in `search_dir(out_dir, k)`; the
    result is the best (`_best_search`), with the evaluations, wall, history, polish starts
    and direct solves of all of them (the levels over every search's solves). Each
    search resumes from its own checkpoint; one not begun starts afresh.

    One search's polish or direct starts are candidates of one CMA-ES run and share
    the region it ended in; each further search samples those regions again
    (docs/notes/direct-method.md, "Independent searches").
    """
    n = job.settings.searches
    jobs = [job.replace_settings(seed=search_seed(job.settings.seed, k), searches=1)
            for k in range(n)]
    per_search = planned_evaluations(jobs[0])
    results: list[OptimizeResult] = []
    for k, sub in enumerate(jobs):
        where = None if out_dir is None else search_dir(out_dir, k)
        if where is not None:
            os.makedirs(where, exist_ok=True)
        again = resume and where is not None and os.path.isfile(
            os.path.join(where, checkpoint.CHECKPOINT_FILE))
        before = sum(r.evaluations for r in results)

        def relay(status, k=k, before=before):
            progress(Status(status.phase, before + status.evaluations,
                            before + status.planned + (n - k - 1) * per_search,
                            f"search {k + 1}/{n} | {status.line}"))

        results.append(optimize(sub, out_dir=where, resume=again,
                                progress=None if progress is None else relay,
                                initial_torques=initial_torques))
    best = _best_search(results)
    history, evaluations, wall = [], 0, 0.0
    for r in results:
        history += [dataclasses.replace(row, evaluations=row.evaluations + evaluations,
                                        wall_s=row.wall_s + wall) for row in r.history]
        evaluations += r.evaluations
        wall += r.wall_s
    summaries = tuple(SearchSummary(
        seed=sub.settings.seed, height_m=r.height_m, feasible=r.feasible,
        max_violation=r.max_violation,
        converged=abs(r.step_check.height_change_m) < problem.STEP_CHECK_HEIGHT_M,
        evaluations=r.evaluations,
        wall_s=r.wall_s, direct_solves=len(r.direct), chosen=k == best)
        for k, (sub, r) in enumerate(zip(jobs, results)))
    return dataclasses.replace(
        results[best], evaluations=evaluations, wall_s=wall, seed=job.settings.seed,
        history=tuple(history),
        polish_starts=tuple(x for r in results for x in r.polish_starts),
        direct=tuple(o for r in results for o in r.direct), searches=summaries)


def _optimize(job: Job, state: SearchState, out_dir, progress, record) -> OptimizeResult:
    workers = Workers(job)
    search = _Search(job, state, workers, out_dir, progress, time.perf_counter() - state.wall_s,
                     record)
    try:
        while state.phase is not Phase.DONE:
            search.run_phase()
            search.enter(next_phase(search.ended(), job.settings))
            search.checkpoint()
    finally:
        workers.close()
    return search.result()


@dataclasses.dataclass
class _Search:
    job: Job
    state: SearchState
    workers: Workers
    out_dir: object
    progress: object
    t_start: float
    record: dict  # the job and start the checkpoint belongs to

    # --- transitions -----------------------------------------------------------------

    def ended(self) -> Ended:
        """The facts `phases.next_phase` decides on, now that `state.phase` has ended."""
        st = self.state
        run = st.run
        return Ended(phase=st.phase, starts_done=st.start,
                     feasible=st.best_feasible_x is not None,
                     lost=run is not None and run.lost,
                     best_lost=bool(st.screened) and best_screen(st.screened).lost,
                     extended=run is not None and run.extended,
                     restarting=st.failed is not None)

    def enter(self, t: Transition) -> None:
        st = self.state
        if t.remember_failed:
            st.failed = st.run
        match t.run:
            case RunChoice.NEW:
                st.run = None  # made when the phase begins
            case RunChoice.EXTENDED:
                st.run.extended = True  # its budget is raised when the phase begins
            case RunChoice.BEST_SCREEN:
                st.run = best_screen(st.screened)
            case RunChoice.RELAXED:
                st.run = self.relaxed(best_screen(st.screened))
            case RunChoice.FAILED:
                st.run = st.failed
        st.phase = t.phase

    def relaxed(self, lost: Run) -> Run:
        """The start of a screen that lost its vault, searched again closer, relaxed by
        the start's own summed violation at first."""
        start = self.workers.evaluate([lost.start_x])[0]
        self.state.evaluations += 1
        return self.new_run(Phase.SCREEN, relaxed_from=lost,
                            allowance=cmaes.summed_violation(list(start.g.values())))

    def checkpoint(self) -> None:
        self.state.wall_s = time.perf_counter() - self.t_start
        checkpoint.save(self.out_dir, self.state, self.record)

    # --- the phases ------------------------------------------------------------------

    def run_phase(self) -> None:
        st = self.state
        if st.phase is Phase.SLSQP:
            self.run_slsqp()
            return
        if st.phase is Phase.DIRECT:
            self.run_direct()
            return
        if st.phase is Phase.FREE:
            self.run_free()
            return
        if st.phase is Phase.PULL:
            self.run_pull()
            return
        self.run_cmaes()
        if st.phase is Phase.SEED:
            st.seed_torques = self.fit_seed()
            st.evaluations += 1
        elif st.phase is Phase.SCREEN:
            st.screened.append(st.run)
            st.start += 1

    def budget(self, phase: Phase) -> int:
        s = self.job.settings
        return {Phase.SEED: s.seed_evaluations, Phase.SCREEN: s.screen_evaluations,
                Phase.CMAES: s.screen_evaluations + s.evaluations}[phase]

    def new_run(self, phase: Phase, *, relaxed_from: Run | None = None,
                allowance: float = 0.0) -> Run:
        """A CMA-ES run for `phase`; relaxed_from: search that run's start again, relaxed
        by `allowance` (summed violation) at first."""
        s, st = self.job.settings, self.state
        if phase is Phase.SEED:
            x0 = np.zeros(problem.SEED_DIM)
        elif relaxed_from is not None:
            x0 = relaxed_from.start_x
        else:
            x0 = problem.node_basis(self.job).from_torques(st.seed_torques)
        sigma = s.seed_sigma0 if phase is Phase.SEED else s.sigma0
        if relaxed_from is not None:
            sigma *= _FALLBACK_SIGMA
        offset = 2 if relaxed_from is not None else int(phase is Phase.SCREEN)
        es = cmaes.CMAES(x0, sigma, seed=s.seed + 1000 * st.start + offset,
                         popsize=s.popsize, max_evaluations=self.budget(phase))
        run = Run(es, np.asarray(x0, dtype=float), start_x=np.asarray(x0, dtype=float),
                  start=st.start if relaxed_from is None else relaxed_from.start)
        if relaxed_from is not None:
            run.allowance0 = allowance
            run.relax_evaluations = round(s.screen_evaluations + _RELAX_FRACTION * s.evaluations)
        return run

    def run_cmaes(self) -> None:
        """Generations of the run of `state.phase` until it stops, each checkpointed."""
        s, st = self.job.settings, self.state
        phase = st.phase
        if st.run is None:
            st.run = self.new_run(phase)
        run = st.run
        es = run.es
        es.extend(self.budget(phase) + (s.evaluations if run.extended else 0))
        tracker = phase is Phase.SEED
        rate_t0, rate_n0 = time.perf_counter(), self.workers.count
        while not es.stop():
            xs = es.ask()
            evals = self.workers.evaluate(xs, tracker=tracker)
            allowance = run.allowance()
            fs = [penalised(e, s.penalty_m, allowance) for e in evals]
            for x, e in zip(xs, evals):
                f = penalised(e, s.penalty_m)  # the best point is judged unrelaxed
                if f < run.best_f:
                    run.best_f, run.best_x = f, np.array(x)
                if tracker:
                    continue
                run.candidates.note(e.height_m, e.max_violation, x)
                if e.feasible and e.height_m > run.best_feasible_h:
                    run.best_feasible_h, run.best_feasible_x = e.height_m, np.array(x)
                    if e.height_m > st.best_feasible_h:
                        st.best_feasible_h, st.best_feasible_x = e.height_m, np.array(x)
                        st.best_feasible_violation = e.max_violation
            es.tell(xs, fs)
            st.evaluations += len(xs)
            i_best = int(np.argmin(fs))
            run.last_violation = evals[i_best].max_violation
            st.history.append(HistoryRow(
                phase=phase.value, start=run.start + 1, generation=es.generation,
                evaluations=st.evaluations, best_height_m=self.best_height(),
                height_m=evals[i_best].height_m, max_violation=evals[i_best].max_violation,
                best_penalised_m=run.best_f, sigma=es.sigma, allowance=allowance,
                wall_s=time.perf_counter() - self.t_start))
            self.checkpoint()
            if self.progress is not None:
                rate = (self.workers.count - rate_n0) / max(time.perf_counter() - rate_t0, 1e-9)
                self.tell(phase.value, self.progress_line(rate), st.evaluations)

    def best_height(self) -> float:
        st = self.state
        return st.best_feasible_h if st.best_feasible_x is not None else math.nan

    def progress_line(self, rate: float) -> str:
        st = self.state
        row = st.history[-1]
        return (f"{row.phase} start {row.start} gen {row.generation} | best feasible "
                f"{self.best_text()} | max violation {row.max_violation:.4f} | "
                f"{rate:.0f} vaults/s")

    def best_text(self) -> str:
        st = self.state
        return f"{st.best_feasible_h:.3f} m" if st.best_feasible_x is not None else "none yet"

    def tell(self, phase: str, line: str, done: int) -> None:
        """Give the progress callable a Status (the plan grows as the search extends)."""
        planned = max(planned_evaluations(self.job), done + self.left_after(phase))
        self.progress(Status(phase, done, planned, line))

    def left_after(self, phase: str) -> int:
        """The polish and direct budgets still ahead of `phase` (at least)."""
        s = self.job.settings
        if phase == Phase.FREE.value:
            return 0
        if phase == Phase.DIRECT.value:
            return _free_budget(s)
        direct = _direct_budget(s) + _free_budget(s)
        return direct if phase == Phase.SLSQP.value else _polish_budget(s) + direct

    def fit_seed(self) -> Poly6Torques:
        """Poly6 fit to the best tracker vault's applied controls (over its duration)."""
        job = self.job
        res = problem.vault(job.scenario, problem.to_controls(job, self.state.run.best_x,
                                                              tracker=True))
        return fit_poly6(res.trajectory["t_s"], problem.applied_controls(job, res))

    def height_change(self, x) -> float:
        """How far the vault at x moves at a quarter of the step (m)."""
        torques = problem.node_basis(self.job).to_torques(x)
        return problem.check_step(self.job.scenario, torques).height_change_m

    def run_slsqp(self) -> None:
        """Polish from several starts, one per worker; choose the result among them."""
        job, s, st = self.job, self.job.settings, self.state
        if st.best_feasible_x is None and st.run is None:
            return
        first = st.best_feasible_x if st.best_feasible_x is not None else st.run.best_x
        candidates = st.run.candidates if st.run is not None else None
        st.polish_starts = tuple(polish.choose_starts(
            first, candidates, s.direct_starts if s.direct_from_search else s.polish_starts))
        if s.slsqp_iterations == 0 or s.direct_from_search:
            return
        start = self.workers.evaluate([st.polish_starts[0]])[0]
        st.evaluations += 1
        before = st.evaluations
        n_starts = len(st.polish_starts)
        # The plan: each start's whole budget, in parallel over the workers.
        polish_plan = n_starts * (s.slsqp_evaluations + 1)

        def on_vaults(done):
            if self.progress is not None:
                self.tell("slsqp", f"slsqp {n_starts} starts | {done} of at most {polish_plan} "
                          f"vaults | best feasible {self.best_text()}", before + done)

        results = self.workers.polish(st.polish_starts, polish.path_samples(job.scenario, start),
                                      on_vaults=on_vaults)
        found = []
        if st.best_feasible_x is not None:
            found.append((st.best_feasible_h, st.best_feasible_x, st.best_feasible_violation))
        best = self.best_height()
        for k, p in enumerate(results):
            st.evaluations += p.evaluations
            if p.x is not None:
                found.append((p.height_m, p.x, p.max_violation))
                best = p.height_m if math.isnan(best) else max(best, p.height_m)
            st.history.append(HistoryRow(
                phase="slsqp", polish_start=k + 1, evaluations=st.evaluations,
                best_height_m=best, height_m=p.height_m if p.x is not None else math.nan,
                max_violation=p.max_violation, slsqp_runs=p.slsqp_runs, restored=p.restored,
                wall_s=time.perf_counter() - self.t_start))
        st.polished = tuple(sorted(found, key=lambda entry: -entry[0]))
        if not found:  # no start could be brought inside: the result stays infeasible
            return
        h, passed_over = self.select(found, best)
        if self.progress is not None:
            heights = ", ".join(f"{p.height_m:.3f}" for p in results)
            restored = sum(p.restored for p in results)
            self.tell("slsqp", f"slsqp done | best feasible {h:.3f} m | "
                      f"{len(results)} starts: {heights} m ({restored} restored; "
                      f"{passed_over} higher passed over, their height not converged "
                      f"at the step)", st.evaluations)

    def select(self, found, best: float) -> tuple[float, int]:
        """Make the highest of `found` (height, x, violation) converged at the step the
        best feasible vault, with its history row; its height and the higher ones
        passed over."""
        st = self.state
        (h, x, violation), passed_over = polish.converged_best(found, self.height_change)
        st.best_feasible_h, st.best_feasible_x, st.best_feasible_violation = h, x, violation
        st.history.append(HistoryRow(
            phase="select", evaluations=st.evaluations, best_height_m=best, height_m=h,
            max_violation=violation, passed_over=passed_over,
            wall_s=time.perf_counter() - self.t_start))
        return h, passed_over

    def run_direct(self) -> None:
        """Direct multiple shooting from the best results so far (or, with direct_from =
        "search", from the open-loop search's starts), one per worker; the result is the
        highest vault feasible by single shooting, as in the polish."""
        s, st = self.job.settings, self.state
        starts = direct_starts(s, st)
        if not starts:  # no polish (or none feasible): the least penalised vault
            fallback = st.best_feasible_x if st.best_feasible_x is not None else (
                st.run.best_x if st.run is not None else None)
            if fallback is None:
                return
            starts = [np.asarray(fallback, dtype=float)]
        n_starts = len(starts)

        before = st.evaluations  # the progress counts iterations as vaults after these
        budget = _direct_plan_iterations(s) * n_starts
        per = _direct_iteration_vaults(s)
        solver = "ipopt (exact)" if s.direct_derivatives == "exact" else s.direct_solver

        seen = [0]

        def on_iterations(done):
            seen[0] = done
            if self.progress is not None:
                self.tell("direct", f"direct {n_starts} starts | {done} {solver} "
                          f"iterations | best feasible {self.best_text()}", before + done * per)

        outcomes = self.workers.direct(starts, on_iterations=on_iterations)
        st.direct = tuple(outcomes)
        found = []
        if st.best_feasible_x is not None:
            found.append((st.best_feasible_h, st.best_feasible_x, st.best_feasible_violation))
        best = self.best_height()
        for k, o in enumerate(outcomes):
            st.evaluations += 1  # the answer simulated again by single shooting
            if o.x is not None and o.feasible:
                found.append((o.height_m, o.x, o.max_violation))
                best = o.height_m if math.isnan(best) else max(best, o.height_m)
            st.history.append(HistoryRow(
                phase="direct", polish_start=k + 1, evaluations=st.evaluations,
                best_height_m=best, height_m=o.height_m if o.feasible else math.nan,
                max_violation=o.max_violation, wall_s=time.perf_counter() - self.t_start))
        if not found:
            return
        h, _ = self.select(found, best)
        if self.progress is not None:
            heights = ", ".join(f"{o.height_m:.3f}" for o in outcomes)
            self.tell("direct", f"direct done | best feasible {h:.3f} m | {n_starts} starts: "
                      f"{heights} m | {levels.levels(outcomes).text()}",
                      before + max(budget, seen[0]) * per)

    def direct_shown(self) -> int:
        """Where the direct phase's progress ended, at least (`run_direct` counts its
        solver's iteration callbacks as vaults, one more than the iterations a stage;
        the state counts one vault a solve): the free phase goes on from there, so the
        progress never goes back."""
        s, st = self.job.settings, self.state
        n = len(st.direct)
        if not n:
            return st.evaluations
        ticks = sum(o.iterations + len(o.stages) for o in st.direct)
        iterations = max(_direct_plan_iterations(s) * n, ticks)
        return st.evaluations - n + iterations * _direct_iteration_vaults(s)

    def ipopt_ticker(self, phase: str, what: str, before: int):
        """An `on_iteration` callback counting IPOPT iterations (in `done[0]`) and telling
        the progress every fifth, from `before` vaults on; returns (callback, done)."""
        done = [0]

        def tick(n):
            done[0] += n
            if self.progress is not None and done[0] % 5 == 0:
                self.tell(phase, f"{what} | {done[0]} ipopt (exact) iterations | "
                          f"best feasible {self.best_text()}",
                          before + done[0] * EXACT_ITERATION_VAULTS)

        return tick, done

    def run_free(self) -> None:
        """Free controls from the best poly6 vault (`free_start`; `exact.solve_free`, on
        the workers' threads in this process)."""
        from mjvault.optimize import exact

        job, s, st = self.job, self.job.settings, self.state
        x = free_start(st)
        if x is None:  # no poly6 vault to start from
            return
        before = self.direct_shown()
        torques = problem.node_basis(job).to_torques(x)
        tick, done = self.ipopt_ticker("free", "free controls", before)
        outcome, space = exact.solve_free(job, torques, step_s=s.free_step_s,
                                          on_iteration=tick, threads=s.workers)
        st.evaluations += 1
        # (the poly6 height nan where no poly6 vault is feasible: no gap)
        poly6_h = st.best_feasible_h if st.best_feasible_x is not None else math.nan
        st.free = (outcome, space, poly6_h)
        st.history.append(HistoryRow(
            phase="free", evaluations=st.evaluations, best_height_m=poly6_h,
            height_m=outcome.height_m if outcome.feasible else math.nan,
            max_violation=outcome.max_violation, wall_s=time.perf_counter() - self.t_start))
        if self.progress is not None:
            poly6 = "none feasible" if math.isnan(poly6_h) else f"{poly6_h:.3f} m"
            self.tell("free", f"free controls done | {_answer_text(outcome)} against poly6 "
                      f"{poly6}", before + max(done[0], FREE_PLAN_ITERATIONS)
                      * EXACT_ITERATION_VAULTS)

    def run_pull(self) -> None:
        """The free answer (`free_answer`: feasible, converged at the step) pulled into
        the poly6 subspace (`exact.solve_pulled`, on the workers' threads in this
        process); its poly6 vault, where feasible, competes with the best so far
        (`select`: the highest converged at the step)."""
        from mjvault.optimize import exact

        job, s, st = self.job, self.job.settings, self.state
        knots = free_answer(job, st.free)
        if knots is None:  # no free vault to pull
            return
        free_done = st.free[0].iterations + len(st.free[0].stages)  # (its callbacks)
        before = self.direct_shown() + max(free_done, FREE_PLAN_ITERATIONS) \
            * EXACT_ITERATION_VAULTS  # (where the free phase's progress ended)
        tick, done = self.ipopt_ticker("pull", "pull into poly6", before)
        t0 = time.perf_counter()
        outcome, path = exact.solve_pulled(job, knots, job, step_s=s.free_step_s,
                                           on_iteration=tick, threads=s.workers)
        st.evaluations += 1
        st.pull = (outcome, tuple({k: v for k, v in step.items() if k != "answer"}
                                  for step in path), time.perf_counter() - t0)
        best = self.best_height()
        st.history.append(HistoryRow(
            phase="pull", evaluations=st.evaluations, best_height_m=best,
            height_m=outcome.height_m if outcome.feasible else math.nan,
            max_violation=outcome.max_violation, wall_s=time.perf_counter() - self.t_start))
        if outcome.x is not None and outcome.feasible:
            found = [(outcome.height_m, outcome.x, outcome.max_violation)]
            if st.best_feasible_x is not None:
                found.append((st.best_feasible_h, st.best_feasible_x,
                              st.best_feasible_violation))
            self.select(found, outcome.height_m if math.isnan(best)
                        else max(best, outcome.height_m))
            if st.free:  # (the gap to the best poly6 vault)
                st.free = (st.free[0], st.free[1], st.best_feasible_h)
        if self.progress is not None:
            self.tell("pull", f"pull done | poly6 {_answer_text(outcome)} | best feasible "
                      f"{self.best_text()}", before + max(done[0], PULL_PLAN_ITERATIONS)
                      * EXACT_ITERATION_VAULTS)

    # --- the result ------------------------------------------------------------------

    def result(self) -> OptimizeResult:
        job, st = self.job, self.state
        basis = problem.node_basis(job)
        if st.best_feasible_x is not None:
            x = st.best_feasible_x
        else:
            x = least_violating(job, st)
            if x is None:
                x = basis.from_torques(st.seed_torques or Poly6Torques())
        torques = basis.to_torques(x)
        knots = free_answer(job, st.free) if job.settings.controls == "free" else None
        if knots is not None:
            torques = knots
        vault = problem.vault(job.scenario, torques)
        e = problem.score(job.scenario, vault, job.bounds)
        check = problem.check_step(job.scenario, torques, vault)
        return OptimizeResult(
            torques=torques,
            height_m=e.height_m,
            feasible=e.feasible,
            max_violation=e.max_violation,
            constraints=e.g,
            evaluations=st.evaluations,
            wall_s=time.perf_counter() - self.t_start,
            seed=job.settings.seed,
            vault=vault,
            step_check=check,
            history=tuple(st.history),
            polish_starts=st.polish_starts,
            direct=st.direct,
            free=st.free,
            pull=st.pull,
        )
