"""The vault as a multiple-shooting problem (`mjvault.optimize.shooting`).

Nodes every `interval_steps` steps of the simulator's own RK4 grid; the last interval
runs from the last node to the release time T, a variable, in whole steps and one
shorter step, exactly as a vault locates its release. Each interval is integrated by
`Simulator.integrate` from its node state, so with zero defects the joined intervals
are the vault that single shooting simulates from take-off.

The problem is the optimiser's own (mjvault.optimize.constraints): every row's path
constraints from the joined trajectory columns (the hand-torque narrowing from the
max-bend time of those rows, so the moving max-bend time is inside the problem), the
bar window at the apex, and the pole pushing at every row. The simulator's stops
become constraints: the chord stays below the release value at every row before T,
reaches it at T (a terminal equality), and an interval the pole cannot hold fails.
The objective is the vault's: the peak of COM height plus upward kinetic energy.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from mjvault.core.controls import Poly6Torques
from mjvault.core.result import VaultResult
from mjvault.core.sim import crossing
from mjvault.core.sim.simulator import SPAN_COMPLETED
from mjvault.core.vaulter import kinematics
from mjvault.optimize import constraints, free, problem
from mjvault.optimize.basis import NodeBasis
from mjvault.optimize.job import Job
from mjvault.optimize.shooting import Layout, MultipleShooting, Solution

# The state in z: positions in m and rad as they are, velocities over 10 m/s, rad/s.
STATE_SCALE = (1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 10.0, 10.0)
HEIGHT_SCALE_M = 1.0  # objective: −height / this
FORCE_SCALE_N = 1000.0  # the pole pushes: −P / this ≤ 0 at every row
INTERVAL_STEPS = 10  # steps of the simulator per interval (0.1 s at 10 ms)
LAST_INTERVAL_MAX = 2  # the last interval may grow to this many intervals' length
# Node coordinates of the poly6 basis are torques over their bounds; the solver keeps them
# in a box this wide (the torque bounds themselves are constraints).
CONTROL_BOX = 2.0
# The release time T is bounded by the transcription (one step past the last node to
# LAST_INTERVAL_MAX intervals past it), a limit of the grid, not of the vault: an answer
# with T on either bound is transcribed again around its own vault with one node more
# (or fewer) and solved on from there, at most this many transcriptions a solve.
REGRID_ROUNDS = 5
# The best feasible iterate a solve passed through is its answer instead of the last
# iterate where the last is infeasible or this much lower (single shooting's heights):
# at a converged answer the two agree to ~1e-9 m (docs/notes/direct-method.md, "The
# relaxed stage's cost, and the best iterate").
BEST_ITERATE_GAIN_M = 1e-6
REGRID_TOL_S = 1e-6  # T this close to a bound is on it (IPOPT relaxes bounds by ~1e-8)


@dataclasses.dataclass(frozen=True)
class Poly6Space:
    """The 21 poly6 coefficients through the optimiser's node basis."""

    basis: NodeBasis

    @property
    def dim(self) -> int:
        return 21

    def controls(self, u) -> Poly6Torques:
        return self.basis.to_torques(u)

    def coordinates(self, torques: Poly6Torques) -> np.ndarray:
        return self.basis.from_torques(torques)


class VaultModel:
    """`shooting.Model` of one job's vault: intervals by the job's Simulator."""

    n_state = 10

    def __init__(self, job: Job, space, *, path_rows: int):
        self.job = job
        self.space = space
        self.n_controls = space.dim
        self.path_rows = path_rows
        sc = job.scenario
        self.dt = sc.timestep_s
        self.length = sc.pole_length_m
        self.release = sc.release_chord_fraction * sc.pole_length_m
        self.release_scale = (1.0 - sc.release_chord_fraction) * sc.pole_length_m
        self._controls: dict[bytes, object] = {}

    def controls(self, u):
        key = np.asarray(u, dtype=float).tobytes()
        c = self._controls.get(key)
        if c is None:
            if len(self._controls) > 2000:
                self._controls.clear()
            c = self._controls[key] = self.space.controls(u)
        return c

    def relevant_controls(self, t0, t1):
        support = getattr(self.space, "support", None)
        return np.arange(self.n_controls) if support is None else support(t0, t1)

    def interval(self, k, state, u, t0, t1):
        sim = problem.simulator(self.job.scenario)
        controls = self.controls(u)
        span_s = t1 - t0
        whole = math.ceil(span_s / self.dt - 1e-9) - 1
        tau = span_s - whole * self.dt
        if whole < 0 or not tau > 0.0:
            return None
        # A last step within 2e-9 of a whole one is a whole one: `whole` is rounded with
        # a tolerance of 1e-9 steps, so tau may exceed dt by that much and the rounding
        # of the subtraction (seen: by 2.2e-12 s, and by 1.000001e-11 s at dt = 10 ms).
        last = None if abs(tau - self.dt) <= 2e-9 * self.dt else tau
        if last is None:
            span = sim.integrate(controls, state[:5], state[5:], t0, whole + 1)
        else:
            span = sim.integrate(controls, state[:5], state[5:], t0, whole, last_step_s=tau)
        if span.stop_reason != SPAN_COMPLETED:
            return None
        cols = sim.columns(controls, span)
        if len(cols["t_s"]) != len(span.t_s):
            return None  # a row the pole cannot hold
        return span, cols

    def end_state(self, piece):
        span = piece[0]
        return np.concatenate([span.qpos[-1], span.qvel[-1]])

    def trajectory(self, pieces) -> dict[str, np.ndarray]:
        """The joined columns: every interval without its end row, the last one whole."""
        names = pieces[0][1].keys()
        parts = [p[1] for p in pieces]
        return {n: np.concatenate([c[n][:-1] for c in parts[:-1]] + [parts[-1][n]])
                for n in names}

    def score(self, pieces, u, t_final):
        tr = self.trajectory(pieces)
        b = self.job.bounds
        height, i = crossing.peak(tr["height_objective_m"], tr["t_s"])
        vz = max(float(tr["com_vz_mps"][i]), 0.0)
        apex_x = float(tr["com_x_m"][i] + tr["com_vx_mps"][i] * vz / kinematics.GRAVITY_MPS2)
        window = b.bar_x_max_m - b.bar_x_min_m
        path = constraints.path_values(tr, self.path_rows, pole_length_m=self.length, bounds=b)
        chord = tr["chord_m"]
        rows = np.minimum(np.arange(self.path_rows), len(chord) - 2)
        before = (chord[rows] - self.release) / self.release_scale  # release not yet
        force = tr["pole_force_N"]
        pushes = -force[np.minimum(np.arange(self.path_rows), len(force) - 1)] / FORCE_SCALE_N
        others = [(b.bar_x_min_m - apex_x) / window, (apex_x - b.bar_x_max_m) / window]
        if b.takeoff_energy_excess_J is not None:
            budget = self.job.scenario.total_energy_J
            start = float(tr["energy_vaulter_J"][0] + tr["energy_pole_J"][0])
            others.append((start - budget - b.takeoff_energy_excess_J) / budget)
        ineq = np.concatenate([path[k].ravel() for k in sorted(path)]
                              + [before, pushes, np.array(others)])
        terminal = np.array([(chord[-1] - self.release) / self.release_scale])
        return -height / HEIGHT_SCALE_M, terminal, ineq


@dataclasses.dataclass(frozen=True)
class Round:
    """One transcription a solve solved (`solve` transcribes again where T ends on a
    bound of its grid): what it cost and where its answer ended."""

    intervals: int  # of the grid (the last one to T)
    iterations: int  # the solver's (its Jacobians where it gives no count)
    wall_s: float
    height_m: float  # single shooting's, of the round's answer
    feasible: bool  # by single shooting and the optimiser's constraints
    release_time_s: float  # T of the answer
    bound: str  # the bound of T the answer ended on: "upper", "lower" or "" (neither)


@dataclasses.dataclass(frozen=True)
class DirectResult:
    torques: Poly6Torques | free.NodeTorques
    height_m: float  # of the transcription (joined intervals)
    vault: VaultResult  # the torques simulated again by single shooting
    evaluation: problem.Evaluation  # of that vault, the optimiser's authority
    solution: Solution
    nodes: int
    rounds: tuple[Round, ...] = ()  # every transcription the solve solved, in order
    kept: int = 0  # the round whose answer this is

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    @property
    def agreement_m(self) -> float:
        return self.vault.height_m - self.height_m


def transcribe(job: Job, start: VaultResult, torques: Poly6Torques, space, *,
               interval_steps: int = INTERVAL_STEPS, place_at_s: float | None = None):
    """The multiple-shooting problem around a vault (`start`, of `torques`), and its
    point z at that vault.

    The nodes are every `interval_steps` rows of `start` up to one interval before its
    release (or before `place_at_s`, which must leave the release inside T's bounds);
    the last interval runs to the release.
    """
    dt = job.scenario.timestep_s
    tr = start.trajectory
    span = interval_steps * dt
    t_release = start.release_time_s
    place = t_release if place_at_s is None else place_at_s
    nodes = max(math.floor(place / span + 1e-9) - 1, 0)
    if nodes * span > t_release - dt + 1e-9:
        raise ValueError(f"a node at {nodes * span:.3f} s would not lie before the vault's "
                         f"release at {t_release:.3f} s")
    times = tuple(k * interval_steps * dt for k in range(nodes + 1))
    layout = Layout(
        node_times=times, state_scale=STATE_SCALE, n_controls=space.dim,
        u_bounds=(-CONTROL_BOX, CONTROL_BOX),
        t_bounds=(times[-1] + dt, times[-1] + LAST_INTERVAL_MAX * span))
    qpos = np.c_[tr["arm_x_m"], tr["arm_z_m"], tr["arm_angle_rad"], tr["shoulder_angle_rad"],
                 tr["hip_angle_rad"]]
    qvel = np.c_[tr["arm_vx_mps"], tr["arm_vz_mps"], tr["arm_angvel_radps"],
                 tr["shoulder_angvel_radps"], tr["hip_angvel_radps"]]
    states = [np.r_[qpos[k * interval_steps], qvel[k * interval_steps]] for k in range(1, nodes + 1)]
    path_rows = nodes * interval_steps + LAST_INTERVAL_MAX * interval_steps + 1
    model = VaultModel(job, space, path_rows=path_rows)
    s0 = np.r_[qpos[0], qvel[0]]
    ms = MultipleShooting(model, layout, s0)
    return ms, layout.join(space.coordinates(torques), states, t_release)


def free_space(job: Job, release_time_s: float, *, interval_steps: int = INTERVAL_STEPS,
               step_s: float = free.STEP_S) -> free.FreeSpace:
    """Free controls with knots every step_s up to the latest release the transcription
    of a vault released at release_time_s allows (and one more)."""
    span = interval_steps * job.scenario.timestep_s
    latest = release_time_s + LAST_INTERVAL_MAX * span
    return free.FreeSpace(knots=math.ceil(latest / step_s - 1e-9) + 2, step_s=step_s,
                          scales_Nm=problem.node_basis(job).scales_Nm)


def solve(job: Job, torques, *, space=None, interval_steps: int = INTERVAL_STEPS,
          maxiter: int = 3000, deadline_s: float | None = None, callback=None,
          solver: str = "slsqp") -> DirectResult:
    """The optimum of the multiple-shooting problem from `torques`, verified.

    space: the control space (`Poly6Space` of the job's node basis by default, or a
    `free.FreeSpace`); a start outside it is taken at its coordinates there (poly6
    torques sampled at the free knots). The start's vault (single shooting) gives the
    node states and the release time; `solver` (IPOPT or SLSQP) solves the lifted
    problem; the answer is
    simulated again by single shooting and scored by the optimiser's own constraints
    (`DirectResult.evaluation`).
    """
    if space is None:
        space = Poly6Space(problem.node_basis(job))
    if not isinstance(space, Poly6Space):
        torques = space.controls(space.coordinates(torques))
    start = problem.vault(job.scenario, torques)
    if not start.pole_released:
        raise ValueError(f"the start does not complete a vault ({start.stop_reason})")
    began = time.perf_counter()
    used = evaluations = integrations = jacobians = 0
    counted = True  # every round's solver reported its iterations
    rounds = []  # (DirectResult, its node times, Round) of each transcription solved
    place_at = None
    while len(rounds) < REGRID_ROUNDS:
        left_s = None if deadline_s is None else deadline_s - (time.perf_counter() - began)
        try:
            ms, z0 = transcribe(job, start, torques, space, interval_steps=interval_steps,
                                place_at_s=place_at)
            if rounds and (ms.layout.node_times == rounds[-1][1]
                           or (left_s is not None and left_s <= 0.0)):
                break  # the same grid again (no room gained), or no time left
            round_began = time.perf_counter()
            solution = ms.solve(z0, maxiter=maxiter - used, deadline_s=left_s,
                                callback=callback, solver=solver)
        except ValueError:  # a later grid that cannot be set up or integrated
            if not rounds:
                raise
            break
        iterations = solution.solver_iterations
        counted = counted and iterations is not None
        if iterations is None:
            iterations = solution.jacobians
        used += iterations
        evaluations += solution.evaluations
        integrations += solution.integrations
        jacobians += solution.jacobians
        result, t_final = _answer(job, space, ms, solution)
        answer, vault, solution = result.torques, result.vault, result.solution
        lo, hi = ms.layout.t_bounds
        bound = "upper" if t_final >= hi - REGRID_TOL_S else (
            "lower" if t_final <= lo + REGRID_TOL_S else "")
        rounds.append((result, ms.layout.node_times, Round(
            ms.layout.intervals, iterations, time.perf_counter() - round_began,
            vault.height_m, result.feasible, float(t_final), bound)))
        if bound == "upper":
            place_at = hi  # one node more
        elif bound == "lower":
            place_at = ms.layout.node_times[-1]  # one node fewer
        else:
            break
        if used >= maxiter or solution.point.failed or not vault.pole_released or (
                deadline_s is not None and time.perf_counter() - began >= deadline_s):
            break
        if len(rounds) < REGRID_ROUNDS and isinstance(space, free.FreeSpace):
            # knots to the new grid's latest release, the space's scales kept
            space = dataclasses.replace(space, knots=free_space(
                job, place_at, interval_steps=interval_steps, step_s=space.step_s).knots)
            answer = space.controls(space.coordinates(answer))
            vault = problem.vault(job.scenario, answer)
        torques, start = answer, vault
    # The best round: feasible by single shooting first, then the highest (a later
    # grid is not a relaxation of an earlier one, and a round may end unconverged).
    kept = max(range(len(rounds)), key=lambda k: preference(rounds[k][0]))
    best = rounds[kept][0]
    solution = dataclasses.replace(
        best.solution, solver_iterations=used if counted else None,
        wall_s=time.perf_counter() - began, evaluations=evaluations,
        integrations=integrations, jacobians=jacobians)
    return dataclasses.replace(best, solution=solution, rounds=tuple(r[2] for r in rounds),
                               kept=kept)



def _answer(job: Job, space, ms, solution) -> tuple[DirectResult, float]:
    """A round's answer, simulated by single shooting, and its final time: the last
    iterate, or the best feasible one the solver passed through (`Solution.best`)
    where that one is higher by BEST_ITERATE_GAIN_M or the last is infeasible."""
    def result(sol):
        u, _, t_final = ms.layout.split(sol.point.z)
        answer = space.controls(u)
        vault = problem.vault(job.scenario, answer)
        return DirectResult(answer, -sol.point.f * HEIGHT_SCALE_M, vault,
                            problem.score(job.scenario, vault, job.bounds), sol,
                            ms.layout.intervals), t_final

    last = result(solution)
    if solution.best is None:
        return last
    # Not the point the solver's verdict is of: no converged answer, whatever it said.
    best = result(dataclasses.replace(solution, point=solution.best, success=False,
                                      message=f"{solution.message} (best iterate)"))
    if not best[0].feasible:
        return last
    if last[0].feasible and best[0].vault.height_m < last[0].vault.height_m + BEST_ITERATE_GAIN_M:
        return last
    return best


def preference(r: DirectResult):
    """The order of answers: feasible by single shooting first, then the highest (of
    infeasible ones, the least violating)."""
    return (r.feasible, r.vault.height_m if r.feasible else -r.evaluation.max_violation)


@dataclasses.dataclass(frozen=True)
class Stage:
    """One solve of a start (`solve_start`): "solve" where nothing is relaxed, else
    "relaxed", "tightened" and, where that one ends infeasible, "tightened by slsqp"."""

    name: str
    solver: str
    iterations: int  # over its rounds
    wall_s: float
    height_m: float  # single shooting's, of its answer
    feasible: bool
    converged: bool  # the solver's own verdict on the answer kept
    rounds: tuple[Round, ...]
    kept: int  # the round whose answer the stage's is

    @classmethod
    def of(cls, name: str, solver: str, r: DirectResult) -> Stage:
        iterations = sum(rd.iterations for rd in r.rounds)
        return cls(name, solver, iterations, r.solution.wall_s, r.vault.height_m, r.feasible,
                   r.solution.success, r.rounds, r.kept)


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A direct solve from one start, as the search keeps it (no trajectories)."""

    x: np.ndarray | None  # node-basis point of the answer (None: the start did not vault)
    height_m: float  # single shooting's, of the answer
    transcription_height_m: float
    feasible: bool  # by single shooting and the optimiser's constraints
    max_violation: float
    defect: float  # largest scaled defect of the last iterate
    success: bool  # the solver's own verdict
    message: str
    iterations: int  # Jacobians built
    wall_s: float
    stages: tuple[Stage, ...] = ()  # each solve of the start, in order: where the time went


def relaxed(job: Job) -> Job:
    """The job with its hand bound narrowing to `direct_relax_hand_Nm` at release."""
    return dataclasses.replace(job, bounds=dataclasses.replace(
        job.bounds, hand_torque_release_Nm=job.settings.direct_relax_hand_Nm))


def solve_start(job: Job, x0, *, on_iteration=None) -> Outcome:
    """`solve` from the node-basis point x0 with the job's direct settings.

    With `direct_relax_hand_Nm` set, the job relaxed (`relaxed`) is solved first, and
    the job itself from that answer where it is a vault feasible for the relaxed job
    (from x0 otherwise). Where that second solve ends infeasible by single shooting,
    SLSQP tightens instead (IPOPT, from a start outside the tightened narrowing,
    sometimes declares the problem infeasible and ends far from any vault; SLSQP has
    no such verdict), and the better of the two answers (`preference`) is kept.
    The Outcome is of the answer kept, with every solve's iterations and wall.
    With `direct_derivatives = "exact"` the start is solved by `exact.solve_start`.
    """
    s = job.settings
    if s.direct_derivatives == "exact":
        from mjvault.optimize import exact

        return exact.solve_start(job, x0, on_iteration=on_iteration,
                                 threads=max(1, s.workers // s.direct_starts))
    basis = problem.node_basis(job)

    def callback(_point):
        if on_iteration is not None:
            on_iteration(1)

    spent = [0, 0.0]  # Jacobians, wall s
    stages: list[Stage] = []

    def run(name, j, torques, solver=s.direct_solver):
        r = solve(j, torques, interval_steps=s.direct_interval_steps,
                  maxiter=s.direct_iterations, deadline_s=s.direct_seconds or None,
                  callback=callback, solver=solver)
        spent[0] += r.solution.jacobians
        spent[1] += r.solution.wall_s
        stages.append(Stage.of(name, solver, r))
        return r

    torques = basis.to_torques(x0)
    try:
        if s.direct_relax_hand_Nm:
            first = run("relaxed", relaxed(job), torques)
            if first.vault.pole_released and first.feasible:
                torques = first.torques
        r = run("tightened" if s.direct_relax_hand_Nm else "solve", job, torques)
        if s.direct_relax_hand_Nm and not r.feasible and s.direct_solver != "slsqp":
            r = max(r, run("tightened by slsqp", job, torques, solver="slsqp"), key=preference)
    except ValueError as exc:  # the start does not vault, or cannot be integrated
        return Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False, str(exc),
                       spent[0], spent[1], tuple(stages))
    return Outcome(basis.from_torques(r.torques), r.vault.height_m, r.height_m, r.feasible,
                   r.evaluation.max_violation, r.solution.point.defect, r.solution.success,
                   r.solution.message, spent[0], spent[1], tuple(stages))
