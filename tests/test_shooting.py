"""Direct multiple shooting: the solver on a problem with a known optimum, and the
vault's transcription against single shooting."""

import math

import numpy as np
import pytest
import scipy.optimize
from conftest import example_torques

from mjvault.core.scenario import BENCHMARK
from mjvault.core.sim.simulator import Simulator
from mjvault.optimize import direct, problem
from mjvault.optimize.constraints import Bounds
from mjvault.optimize.job import Job
from mjvault.optimize.shooting import Layout, MultipleShooting

# ---------------------------------------------------------------------------------------
# The brachistochrone: a bead from rest at the origin to (XF, YF) in least time; the
# optimum is the cycloid through both points. Its control (the direction of motion from
# the downward vertical) is linear in time, so piecewise-linear controls contain it, and
# the only error left is the RK4 step's.

G = 9.81
XF, YF = 2.0, -1.0
STEP = 0.01
KNOTS = np.linspace(0.0, 1.2, 13)
# RK4 at 10 ms against the exact time: the error is O(h^4) of a ~0.8 s motion; measured
# 5e-8 s. 1e-6 s fails any solver that stops short or any defect not driven to zero.
BRACHISTOCHRONE_TOL_S = 1e-6


def _cycloid_time():
    phi = scipy.optimize.brentq(lambda p: (p - math.sin(p)) / (1 - math.cos(p)) - XF / -YF,
                                1e-3, 2 * math.pi - 1e-6)
    r = -YF / (1.0 - math.cos(phi))
    return phi * math.sqrt(r / G)


class Brachistochrone:
    n_state = 3
    n_controls = len(KNOTS)

    def _rate(self, s, theta):
        _, _, v = s
        return np.array([v * math.sin(theta), -v * math.cos(theta), G * math.cos(theta)])

    def interval(self, k, s, u, t0, t1):
        def theta(t):
            return float(np.interp(t, KNOTS, u))

        t = t0
        for _ in range(math.ceil((t1 - t0) / STEP - 1e-9)):
            h = min(STEP, t1 - t)
            k1 = self._rate(s, theta(t))
            k2 = self._rate(s + h / 2 * k1, theta(t + h / 2))
            k3 = self._rate(s + h / 2 * k2, theta(t + h / 2))
            k4 = self._rate(s + h * k3, theta(t + h))
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        return s

    def end_state(self, piece):
        return piece

    def score(self, pieces, u, t_final):
        end = pieces[-1]
        return t_final, np.array([end[0] - XF, end[1] - YF]), np.array([-t_final])


@pytest.mark.parametrize("solver", ["slsqp", "ipopt"])
def test_brachistochrone_reaches_the_cycloid_time(solver):
    layout = Layout(node_times=(0.0, 0.2, 0.4, 0.6), state_scale=(1.0, 1.0, 5.0),
                    n_controls=len(KNOTS), u_bounds=(-1.0, 4.0), t_bounds=(0.61, 1.2))
    model = Brachistochrone()
    ms = MultipleShooting(model, layout, np.zeros(3))
    u0 = np.full(len(KNOTS), 1.0)  # a straight-ish slide, not the cycloid
    s, states = np.zeros(3), []
    for k in range(3):
        s = model.interval(k, s, u0, layout.node_times[k], layout.node_times[k + 1])
        states.append(s)
    solution = ms.solve(layout.join(u0, states, 1.0), maxiter=500, solver=solver)
    assert solution.success, solution.message
    assert solution.point.defect < 1e-8
    assert abs(solution.point.f - _cycloid_time()) < BRACHISTOCHRONE_TOL_S


def test_unknown_solver_is_refused():
    layout = Layout(node_times=(0.0, 0.2), state_scale=(1.0, 1.0, 5.0),
                    n_controls=len(KNOTS), t_bounds=(0.21, 1.2))
    ms = MultipleShooting(Brachistochrone(), layout, np.zeros(3))
    with pytest.raises(ValueError, match="solver"):
        ms.solve(np.zeros(layout.size), solver="newton")


def test_structured_jacobian_matches_central_differences():
    """Every column of the structured forward-difference Jacobian against central
    differences of whole points (an independent route: nothing cached, every piece
    integrated again)."""
    layout = Layout(node_times=(0.0, 0.2, 0.4), state_scale=(1.0, 1.0, 5.0),
                    n_controls=len(KNOTS), t_bounds=(0.41, 1.2))
    model = Brachistochrone()
    ms = MultipleShooting(model, layout, np.zeros(3))
    rng = np.random.default_rng(3)
    z = layout.join(rng.uniform(0.5, 1.5, len(KNOTS)), rng.uniform(-0.5, 0.5, (2, 3)) + [0, 0, 2],
                    0.8)
    grad, jeq, _ = ms.jacobian(z)
    h = 1e-5
    for i in range(len(z)):
        e = np.zeros(len(z))
        e[i] = h
        plus, minus = MultipleShooting(model, layout, np.zeros(3)), MultipleShooting(
            model, layout, np.zeros(3))
        p, m = plus.point(z + e), minus.point(z - e)
        np.testing.assert_allclose(jeq[:, i], (p.eq - m.eq) / (2 * h), rtol=1e-4, atol=1e-5)
        assert grad[i] == pytest.approx((p.f - m.f) / (2 * h), abs=1e-5)


# ---------------------------------------------------------------------------------------
# The vault.

JOB = Job(scenario=BENCHMARK)


def test_partial_step_reproduces_the_located_release():
    """A span of no whole steps and one step of τ from the last row before the release
    is the vault's release row, to the bit (the same trial the vault locates it with)."""
    torques = example_torques()
    sim = Simulator(BENCHMARK)
    vault = sim.run(torques)
    assert vault.stop_reason == "released"
    tr = vault.trajectory
    n = len(tr["t_s"]) - 2
    q = [tr[k][n] for k in ("arm_x_m", "arm_z_m", "arm_angle_rad", "shoulder_angle_rad",
                            "hip_angle_rad")]
    v = [tr[k][n] for k in ("arm_vx_mps", "arm_vz_mps", "arm_angvel_radps",
                            "shoulder_angvel_radps", "hip_angvel_radps")]
    tau = tr["t_s"][-1] - tr["t_s"][n]
    span = sim.integrate(torques, q, v, tr["t_s"][n], 0, last_step_s=tau)
    assert span.stop_reason == "completed"
    assert span.qpos[-1][0] == tr["arm_x_m"][-1]
    assert span.qvel[-1][4] == tr["hip_angvel_radps"][-1]
    with pytest.raises(ValueError, match="last_step_s"):
        sim.integrate(torques, q, v, 0.0, 1, last_step_s=2 * BENCHMARK.timestep_s)


@pytest.fixture(scope="module")
def transcribed():
    torques = example_torques()
    start = problem.vault(JOB.scenario, torques)
    space = direct.Poly6Space(problem.node_basis(JOB))
    ms, z0 = direct.transcribe(JOB, start, torques, space)
    return start, ms, z0


def test_zero_defects_reproduce_single_shooting(transcribed):
    """At the nodes of a simulated vault the defects vanish, and the joined intervals are
    that vault: the same rows, the same height and constraints."""
    start, ms, z0 = transcribed
    point = ms.point(z0)
    # Each interval starts from a recorded row at the clock k·dt, where the vault's
    # clock is the k-fold sum of dt: a last-bit difference, amplified by ≤ 2e3.
    assert point.defect < 1e-10
    assert -point.f == pytest.approx(start.height_m, abs=1e-9)
    joined = ms.model.trajectory(point.pieces)
    assert len(joined["t_s"]) == len(start.trajectory["t_s"])
    np.testing.assert_allclose(joined["com_z_m"], start.trajectory["com_z_m"], atol=1e-9)
    assert point.eq[-1] == pytest.approx(0.0, abs=1e-9)  # released at T
    ev = problem.score(JOB.scenario, start, JOB.bounds)
    # The transcription's inequalities hold their worst value where the vault's do.
    assert float(np.max(point.ineq)) == pytest.approx(
        max(v for k, v in ev.g.items() if k not in ("pole_released", "pole_pushes")), abs=1e-9)


def test_vault_jacobian_against_central_differences(transcribed):
    """Columns of a node state, a control coordinate and the release time against
    central differences of whole points (an independent route)."""
    _, ms, z0 = transcribed
    grad, jeq, _ = ms.jacobian(z0)
    nu = ms.layout.n_controls
    h = 1e-6
    for i in (0, 9, nu + 3, nu + 17, len(z0) - 1):
        e = np.zeros(len(z0))
        e[i] = h
        p, m = ms.point(z0 + e), ms.point(z0 - e)
        central = (p.eq - m.eq) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(central))))
        # Forward against central differences at 1e-6: the O(h) term of a defect whose
        # curvature is ~1e3 (the interval's sensitivities squared) is ~1e-3 of its slope.
        assert np.max(np.abs(jeq[:, i] - central)) <= 2e-3 * scale
        assert grad[i] == pytest.approx((p.f - m.f) / (2 * h), rel=2e-3, abs=1e-6)


def test_an_interval_a_rounding_error_longer_than_whole_steps_is_whole_steps():
    """An interval of 20 steps and 2.2e-12 s (a release time rounded so) integrates as
    20 whole steps instead of asking for a last step longer than the step."""
    torques = example_torques()
    start = problem.vault(JOB.scenario, torques)
    space = direct.Poly6Space(problem.node_basis(JOB))
    model = direct.VaultModel(JOB, space, path_rows=10)
    tr = start.trajectory
    names = ("arm_x_m", "arm_z_m", "arm_angle_rad", "shoulder_angle_rad", "hip_angle_rad",
             "arm_vx_mps", "arm_vz_mps", "arm_angvel_radps", "shoulder_angvel_radps",
             "hip_angvel_radps")
    state = np.array([tr[n][20] for n in names])
    u = space.coordinates(torques)
    exact = model.interval(1, state, u, 0.2, 0.4)
    over = model.interval(1, state, u, 0.2, 0.4 + 2.2e-12)
    assert exact is not None and over is not None
    assert len(over[0].t_s) == len(exact[0].t_s) == 21
    assert np.array_equal(model.end_state(over), model.end_state(exact))


def test_a_last_step_a_rounding_above_a_whole_step_is_a_whole_step(transcribed):
    """Interval ends within rounding of 20 steps and 1e-9 of a step past a node (the
    tolerance the whole steps are counted with): each is integrated, none asks the
    simulator for a last step longer than the step. (Before the tolerance was widened,
    two of these ends raised, e.g. t1 = 0.40000000001 s from the node at 0.2 s.)"""
    _, ms, z0 = transcribed
    u, states, _ = ms.layout.split(z0)
    dt = JOB.scenario.timestep_s
    for k in (1, 2, 3):
        t0 = ms.layout.node_times[k]
        t1 = t0 + dt * (20 + 1e-9)
        for _ in range(200):
            t1 = np.nextafter(t1, -1.0)
        for _ in range(400):
            t1 = np.nextafter(t1, 1.0)
            assert ms.model.interval(k, states[k - 1], u, t0, float(t1)) is not None


def _fake_rounds(monkeypatch, answers):
    """MultipleShooting.solve replaced: round k returns answers[k](layout, z0) as its
    point (7 iterations, 8 Jacobians); the layouts solved are recorded."""
    from mjvault.optimize import shooting

    layouts = []

    def fake_solve(self, z0, *, maxiter, deadline_s=None, callback=None, solver="slsqp"):
        layouts.append((self.layout, maxiter))
        z = answers[min(len(layouts), len(answers)) - 1](self.layout, np.array(z0, dtype=float))
        return shooting.Solution(self.point(z), True, "fake", 7, 0.0, 1, 1, 8)

    monkeypatch.setattr(shooting.MultipleShooting, "solve", fake_solve)
    return layouts


def _on_upper_bound(layout, z):
    z[-1] = layout.t_bounds[1] - 1e-7  # on it, to REGRID_TOL_S
    return z


def test_an_answer_on_the_release_time_bound_is_transcribed_again(monkeypatch):
    """The grid bounds T (a limit of the transcription, not of the vault): a solve whose
    answer has T on its upper bound goes on from a grid with one node more, and stops
    once T is inside; iterations count over the rounds."""
    layouts = _fake_rounds(monkeypatch, [_on_upper_bound, lambda layout, z: z])
    r = direct.solve(JOB, example_torques(), maxiter=100)
    assert len(layouts) == 2
    (first, _), (second, budget) = layouts
    assert len(second.node_times) == len(first.node_times) + 1
    assert second.t_bounds[1] > first.t_bounds[1]
    assert budget == 100 - 7  # the second round gets what the first left
    assert r.solution.solver_iterations == 14 and r.solution.jacobians == 16
    # Each round is recorded: its grid, iterations, and where its T ended.
    assert [(rd.intervals, rd.iterations, rd.bound) for rd in r.rounds] == [
        (first.intervals, 7, "upper"), (second.intervals, 7, "")]
    assert r.rounds[0].release_time_s == pytest.approx(first.t_bounds[1], abs=1e-6)
    assert r.rounds[r.kept].height_m == r.vault.height_m


def test_a_later_round_worse_than_an_earlier_one_is_not_the_answer(monkeypatch):
    """A later grid is no relaxation of an earlier one, and its round may end worse: the
    answer is the best round by single shooting (feasible first, then highest)."""
    def weaker(layout, z):
        z[:21] *= 0.2  # torques at a fifth: a lower vault
        return z

    start = problem.vault(JOB.scenario, example_torques())
    _fake_rounds(monkeypatch, [_on_upper_bound, weaker])
    r = direct.solve(JOB, example_torques(), maxiter=100)
    assert r.torques == direct.Poly6Space(problem.node_basis(JOB)).controls(
        problem.node_basis(JOB).from_torques(example_torques()))
    assert r.vault.height_m == pytest.approx(start.height_m, abs=1e-9)
    assert r.kept == 0 and r.rounds[1].height_m < r.rounds[0].height_m


def test_free_controls_on_the_bound_in_every_round_end_in_their_own_space(monkeypatch):
    """Free controls regrid with more knots; when the rounds run out on the bound, the
    answer is read in the space of its own round."""
    # Every answer counts as on the upper bound (a T moved onto it would not integrate
    # past this vault's release).
    layouts = _fake_rounds(monkeypatch, [lambda layout, z: z])
    monkeypatch.setattr(direct, "REGRID_TOL_S", 1.0)
    monkeypatch.setattr(direct, "REGRID_ROUNDS", 3)
    start = problem.vault(JOB.scenario, example_torques())
    space = direct.free_space(JOB, start.release_time_s)
    r = direct.solve(JOB, example_torques(), space=space, maxiter=100)
    # The third grid would need a node past this vault's release: not transcribed.
    assert len(layouts) == 2
    for layout, _ in layouts:  # the knots reach every grid's latest release
        assert (layout.n_controls // 3 - 1) * space.step_s >= layout.t_bounds[1]
    assert r.torques.knots * 3 in {layout.n_controls for layout, _ in layouts}


# ---------------------------------------------------------------------------------------
# The best iterate: a solver can pass through an optimum without declaring it and walk
# away from it (IPOPT with a limited-memory Hessian, until its iteration limit).


def _point(z, f, violation=0.0, failed=False):
    from mjvault.optimize.shooting import Point

    return Point(np.asarray(z, dtype=float), f, np.array([violation]), np.array([-1.0]), [],
                 failed)


def test_the_best_iterate_is_the_lowest_feasible_one_and_only_where_it_beats_the_last():
    from mjvault.optimize.shooting import FEASIBLE_VIOLATION, BestIterate

    best = BestIterate()
    for p in (_point([1], -2.0), _point([2], -5.0, violation=10 * FEASIBLE_VIOLATION),
              _point([3], -9.0, failed=True), _point([4], -1.0)):
        best.note(p)
    assert best.point.z.tolist() == [1.0]  # not the infeasible or failed lower ones
    assert best.better_than(_point([5], -1.5)).z.tolist() == [1.0]  # feasible, but higher f
    assert best.better_than(_point([6], -3.0)) is None  # the last is better
    assert best.better_than(_point([7], -9.0, violation=1.0)).z.tolist() == [1.0]
    assert best.better_than(_point([1], -2.0)) is None  # it is the last


LOOSE = Job(scenario=BENCHMARK, bounds=Bounds(
    hand_torque_Nm=1e4, hand_torque_release_Nm=1e4, shoulder_torque_Nm=1e4, hip_torque_Nm=1e4,
    shoulder_power_W=None, hip_power_W=None, shoulder_min_rad=-10.0, shoulder_max_rad=10.0,
    hip_min_rad=-10.0, hip_max_rad=10.0, bar_x_min_m=-100.0, bar_x_max_m=100.0))


def _weaker(layout, z):
    z[:21] *= 0.2  # torques at a fifth: a lower vault
    return z


def _fake_best(monkeypatch, last, best):
    """MultipleShooting.solve replaced: its last iterate last(layout, z0), its best
    feasible iterate best(layout, z0)."""
    from mjvault.optimize import shooting

    def fake_solve(self, z0, *, maxiter, deadline_s=None, callback=None, solver="slsqp"):
        z0 = np.array(z0, dtype=float)
        return shooting.Solution(self.point(last(self.layout, z0.copy())), True, "limit", 7,
                                 0.0, 1, 1, 8, self.point(best(self.layout, z0.copy())))

    monkeypatch.setattr(shooting.MultipleShooting, "solve", fake_solve)


@pytest.mark.parametrize("case", ["higher", "lower", "infeasible"])
def test_a_higher_feasible_iterate_passed_through_is_the_answer(monkeypatch, case):
    """The answer is the best feasible iterate where single shooting finds it feasible
    and higher than the last iterate by BEST_ITERATE_GAIN_M; otherwise the last."""
    job = JOB if case == "infeasible" else LOOSE  # the example vault breaks the benchmark's bounds
    start = problem.vault(job.scenario, example_torques())
    if case == "lower":
        _fake_best(monkeypatch, last=lambda layout, z: z, best=_weaker)
    else:
        _fake_best(monkeypatch, last=_weaker, best=lambda layout, z: z)
    r = direct.solve(job, example_torques(), maxiter=100)
    taken = case == "higher"
    assert r.solution.message == ("limit (best iterate)" if taken else "limit")
    assert r.solution.success == (not taken)  # the verdict was of the last iterate
    at_start = r.vault.height_m == pytest.approx(start.height_m, abs=1e-9)
    assert at_start == (case != "infeasible")
