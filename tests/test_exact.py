"""The direct method with exact derivatives (mjvault.optimize.exact), against the
simulator it transcribes, against differences of itself and on a problem whose optimum is
known (the brachistochrone)."""

import dataclasses
import json
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import example_torques

from mjvault.core.scenario import BENCHMARK
from mjvault.io.config import ConfigError
from mjvault.optimize import constraints, exact, free, problem
from mjvault.optimize.job import Job, Settings, load_job

ca = pytest.importorskip("casadi")

STARTS = Path(__file__).parents[1] / "docs" / "notes" / "data" / "exact-starts.json"
# The B-splines pass through the pole table's nodes and differ from the table's own
# interpolation between them by ~1e-9 of the force: over 50 steps of 10 ms the state
# moved 3e-10 (measured on an optimum); rounding alone would give ~1e-13.
STATE_ATOL = 1e-8
# The transcription's objective and path values at a vault are the simulator's numbers
# computed again (B-spline force aside): the same 1e-8.
VALUE_ATOL = 1e-8
# Central differences with a step of 1e-6 on O(1) variables: truncation ~1e-12 × the
# third derivative (the stiff pole makes it ~1e3), rounding ~1e-10 / 1e-6.
DIFFERENCE_RTOL = 1e-5
# The chord between two fine steps from the cubic through its values and rates there,
# against the vault's at half the fine step (the cubic's h⁴ error and the two
# integrations' difference): at most 2.5e-6 m with half steps over the example vault,
# 1.5e-7 m with quarter steps; 2e-5 m is 1/50 of exact.TOUCH_MARGIN_M, the margin
# that estimate keeps.
HERMITE_ATOL = 2e-5
# The fine vault's window of equal steps to its release against the simulator's full
# fine steps and a shorter one (two RK4 integrations on steps of at most 2.5 ms): its
# chord at release and height 8e-9 and 7e-8 m apart over the example vault; 1e-6 m.
WINDOW_ATOL = 1e-6
# The Hessian from another colouring: the same products summed in another order; the
# two agreed to 3e-16 of the largest entry on a grid and on an accuracy round's.
HESSIAN_RTOL = 1e-12
EXACT = Settings(method="direct", direct_derivatives="exact", direct_relax_hand_Nm=200.0)
# Knots added after a free space's last and IPOPT iterations of the solve with and
# without them: without the knots fixed, the iterates were 0.09 (knots over their
# bounds) apart after 10 iterations, the same after 5.
KNOTS_AFTER = 6
FEW_ITERATIONS = 10
# A poly6's samples at the knots, off the poly6 profiles by `exact.pull_rows`: rounding
# only (knot values of order 1, rows orthonormal); 1e-10.
POLY6_SAMPLES_ATOL = 1e-10


@pytest.fixture(scope="module", autouse=True)
def virtual_machine():
    """CasADi's virtual machine for the steps (compiling them takes a minute on first
    use; `test_the_compiled_steps_are_the_virtual_machines` checks the compiled form)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MJVAULT_EXACT_COMPILED", "0")
    exact.model.cache_clear()
    yield
    exact.model.cache_clear()
    mp.undo()


@pytest.fixture(scope="module")
def vault():
    """The example torques' benchmark vault (it lets go of the pole at 0.89 s), its
    node-basis point and the job's CasADi model."""
    job = Job(settings=EXACT)
    basis = problem.node_basis(job)
    x = basis.from_torques(example_torques())
    result = problem.vault(BENCHMARK, basis.to_torques(x))
    assert result.pole_released
    return job, x, result, exact.model(job.scenario, exact.Poly6(basis), job.bounds)


def test_the_casadi_vault_is_the_simulators_on_its_grid(vault):
    """One RK4 step of the CasADi model a row reproduces the simulator's trajectory
    (MuJoCo's dynamics and the pole table's force) over the first 0.5 s."""
    _, x, result, m = vault
    tr = result.trajectory
    cols = ("arm_x_m", "arm_z_m", "arm_angle_rad", "shoulder_angle_rad", "hip_angle_rad",
            "arm_vx_mps", "arm_vz_mps", "arm_angvel_radps", "shoulder_angvel_radps",
            "hip_angvel_radps")
    states = np.c_[[tr[c] for c in cols]].T
    assert np.allclose(m.y0, states[0], atol=1e-12, rtol=0)
    y = m.y0
    worst = 0.0
    for k in range(50):
        y = m.advance(y, x, k * m.dt, m.dt)
        worst = max(worst, float(np.max(np.abs(y - states[k + 1]))))
    assert worst < STATE_ATOL
    assert worst > 0.0  # two implementations, not one compared with itself


def test_a_grid_transcription_at_a_vault_is_that_vault(vault):
    """At the simulator's own vault (defects zero) the grid transcription's objective is
    the vault's height and its hand, shoulder-power and release rows give the values
    the optimiser's constraints compute from the trajectory."""
    job, x, result, m = vault
    n, ib, tb, T, _ = exact.vault_times(job, problem.node_basis(job).to_torques(x))
    pb = exact.Grid(m, n, ib)
    w = pb.guess(x, T)
    g = np.array(ca.Function("g", [pb.w], [pb.g])(w)).ravel()
    f = float(ca.Function("f", [pb.w], [pb.f])(w))
    rows = g[:pb.k * (n + 1)].reshape(n + 1, pb.k)
    assert np.max(np.abs(rows[:, :10])) < 1e-12  # the defects
    assert abs(-f - result.height_m) < VALUE_ATOL
    e = problem.score(BENCHMARK, result, job.bounds)
    hand = max(np.max(np.abs(rows[:, 10])), np.max(np.abs(rows[ib - 1:, pb.k + pb.NARROWED])))
    assert abs((hand - 1.0) - e.g["hand_torque"]) < VALUE_ATOL
    assert abs((np.max(np.abs(rows[:, 13])) - 1.0) - e.g["shoulder_power"]) < VALUE_ATOL
    assert abs(float(rows[-1, pb.k + pb.BELOW_RELEASE])) < 1e-9  # the chord at release
    assert T == pytest.approx(result.release_time_s, abs=1e-12)
    assert exact.constraints.max_bend_time(result.trajectory["t_s"],
                                           result.trajectory["chord_m"]) == pytest.approx(tb)


def test_first_and_second_derivatives_match_differences(vault):
    """The Jacobian of the constraints and the Hessian of the Lagrangian, along random
    directions, against central differences of the constraints and of the Lagrangian's
    gradient."""
    job, x, _, m = vault
    n, ib, _, T, _ = exact.vault_times(job, problem.node_basis(job).to_torques(x))
    pb = exact.Grid(m, n, ib)
    w = pb.guess(x, T)
    lam = ca.MX.sym("lam", pb.g.shape[0])
    lag = pb.f + ca.dot(lam, pb.g)
    g = ca.Function("g", [pb.w], [pb.g])
    jac = ca.Function("J", [pb.w], [ca.jacobian(pb.g, pb.w)])
    grad = ca.Function("dL", [pb.w, lam], [ca.gradient(lag, pb.w)])
    hess = ca.Function("H", [pb.w, lam], [ca.hessian(lag, pb.w)[0]])
    rng = np.random.default_rng(3)
    l0 = rng.normal(size=pb.g.shape[0])
    J, H = np.array(jac(w)), np.array(hess(w, l0))
    eps = 1e-6
    for _ in range(3):
        d = rng.normal(size=w.size)
        dg = (np.array(g(w + eps * d)) - np.array(g(w - eps * d))).ravel() / (2 * eps)
        dl = (np.array(grad(w + eps * d, l0)) - np.array(grad(w - eps * d, l0))).ravel() / (2 * eps)
        for exact_value, difference in ((J @ d, dg), (H @ d, dl)):
            assert np.max(np.abs(exact_value - difference)) <= DIFFERENCE_RTOL * (
                1.0 + np.max(np.abs(exact_value)))


def test_free_controls_transcribe_the_simulators_free_vault(vault):
    """Free controls (piecewise-linear knot torques): on the simulator's grid the
    transcription at the vault of `free.NodeTorques` (the example torques sampled at
    knots every 50 ms) has zero defects and that vault's height, and its torque at each
    row is the simulator's."""
    job, x, result, _ = vault
    space = exact.free_space(job, result.release_time_s)
    u = space.coordinates(problem.node_basis(job).to_torques(x))
    controls = space.controls(u)
    free_vault = problem.vault(BENCHMARK, controls)
    assert free_vault.pole_released
    m = exact.model(BENCHMARK, exact.Free(space), job.bounds)
    n, ib, _, T, _ = exact.vault_times(job, controls)
    pb = exact.Grid(m, n, ib)
    w = pb.guess(u, T)
    g = np.array(ca.Function("g", [pb.w], [pb.g])(w)).ravel()
    rows = g[:pb.k * (n + 1)].reshape(n + 1, pb.k)
    assert np.max(np.abs(rows[:, :10])) < 1e-12
    f = float(ca.Function("f", [pb.w], [pb.f])(w))
    assert abs(-f - free_vault.height_m) < VALUE_ATOL
    hand = rows[:, 10] * job.bounds.hand_torque_Nm  # the row's T1 over its bound
    assert np.allclose(hand, free_vault.trajectory["torque_hand_Nm"][1:], atol=1e-9, rtol=0)
    with pytest.raises(ValueError, match="not a whole number of steps"):
        exact.free_space(job, 1.0, step_s=0.015)


def test_a_grid_with_its_vault_on_the_fine_step_is_both_vaults(vault):
    """An accuracy round's grid (`fine`) at the simulator's vaults: its fine-step rows
    (a quarter step, the step check's) have zero defects and the chord at its release
    value at their release row, its accuracy row is the simulator's height at the step
    minus that at the fine step, and the chord between two fine steps (the cubic at the
    middle) is the vault's there at half the fine step; a round's multipliers map onto
    the same grid unchanged."""
    job, x, result, m = vault
    torques = problem.node_basis(job).to_torques(x)
    n, ib, _, T, _ = exact.vault_times(job, torques)
    hf = BENCHMARK.timestep_s / exact.FINE_DIVISIONS
    fine = problem.vault(BENCHMARK.replace(timestep_s=hf), torques)
    finer = problem.vault(BENCHMARK.replace(timestep_s=hf / 2), torques)
    assert fine.pole_released and finer.pole_released
    nf = int(np.floor(fine.release_time_s / hf - 1e-9)) - exact.FINE_DIVISIONS
    pb = exact.Grid(m, n, ib, fine=nf)
    w = pb.guess(x, T, fine.release_time_s)
    g = np.array(ca.Function("g", [pb.w], [pb.g])(w)).ravel()
    main = pb.k * pb.N
    shadow = g[main:main + pb.kf * pb.Nf].reshape(pb.Nf, pb.kf)
    assert np.max(np.abs(shadow[:, :10])) < 1e-12
    # Its last steps are a window of equal ones, not the simulator's full steps and a
    # shorter one: two RK4 integrations on steps of at most 2.5 ms (WINDOW_ATOL).
    assert abs(shadow[-1, 10]) < WINDOW_ATOL  # the chord at its release value
    assert abs(g[-1] - (result.height_m - fine.height_m)) < WINDOW_ATOL
    assert result.height_m != fine.height_m  # two vaults, not one compared with itself
    # The middles of the full fine steps against the rows between of the vault at half
    # the fine step (its own integration): a cubic through values and rates errs by
    # h⁴ c''''/384.
    release = BENCHMARK.release_chord_fraction * BENCHMARK.pole_length_m
    middles = shadow[:nf, 11] + release
    rows = np.asarray(finer.trajectory["chord_m"])[1:2 * nf:2]
    assert np.max(np.abs(middles - rows)) < HERMITE_ATOL
    lam = {"lam_g": np.arange(g.size, dtype=float), "lam_x": np.arange(w.size, dtype=float)}
    lg, lx = pb.warm(pb, lam)
    assert np.array_equal(lg, lam["lam_g"]) and lx.size == w.size
    assert np.count_nonzero(lx) == pb.nc + 1  # controls (one of them 0) T and Tf
    with pytest.raises(ValueError, match="same vaults"):
        exact.Grid(m, n, ib).warm(pb, lam)
    # From a grid without the fine vault (an accuracy round from a grid round's answer):
    # the grid's rows and the rows after them as they were, the fine vault's none.
    plain = exact.Grid(m, n, ib)
    gp = plain.g.shape[0]
    lg, lx = pb.warm(plain, {"lam_g": np.arange(1.0, gp + 1), "lam_x": np.arange(
        1.0, plain.w.shape[0] + 1)})
    assert lg.size == g.size and lx.size == w.size
    assert np.array_equal(lg[:main], np.arange(1.0, main + 1))
    assert not lg[main:main + pb.kf * pb.Nf].any()
    tail = lg[main + pb.kf * pb.Nf:]
    assert np.array_equal(tail[:plain.tail_rows], np.arange(main + 1.0, gp + 1))
    assert not tail[plain.tail_rows:].any() and tail.size == plain.tail_rows + 2
    assert np.array_equal(lx[:pb.nc + 1], np.arange(1.0, pb.nc + 2)) and not lx[pb.nc + 1:].any()


def test_the_hessian_from_a_star_colouring_is_the_one_casadi_builds(vault):
    """`exact.hessian` (products on the seeds of `star_coloring2`, each entry read where
    its colour is alone in its row) against the Hessian of the Lagrangian CasADi builds
    itself (`ca.hessian`, its own colouring), entry by entry, on a grid at the vault
    with random multipliers: an entry read from the wrong product would hold the sum of
    two entries of its row. (On an accuracy round's grid the two agreed as well; CasADi's
    own colouring of it takes 20 s.)"""
    job, x, _, m = vault
    n, ib, _, T, _ = exact.vault_times(job, problem.node_basis(job).to_torques(x))
    pb = exact.Grid(m, n, ib)
    w = pb.guess(x, T)
    lam_g = np.random.default_rng(5).normal(size=pb.g.shape[0])
    ours = ca.triu(exact.hessian(pb.w, pb.f, pb.g)(w, [], 0.7, lam_g)).full()
    lam = ca.MX.sym("lam", pb.g.shape[0])
    theirs = ca.Function("H", [pb.w, lam], [ca.triu(ca.hessian(
        0.7 * pb.f + ca.dot(lam, pb.g), pb.w)[0])])(w, lam_g).full()
    assert np.count_nonzero(theirs) > 10 * w.size  # not a diagonal: cross terms read
    assert np.max(np.abs(ours - theirs)) <= HESSIAN_RTOL * np.max(np.abs(theirs))


def test_the_hessian_summed_from_the_steps_is_the_coloured_one(vault):
    """`exact.block_hessian` (each step's dense pieces, Σ J_kᵀ H_k J_k, and the
    colouring of what is left) against `exact.hessian` (the colouring of the whole
    graph, itself checked against CasADi's above), entry by entry with random
    multipliers, on every transcription the method solves: a grid, a grid with its
    vault on the fine step (a short one: the Hessian does not ask for a vault), the
    two-phase transcription and a grid of free controls. A piece's number left out of
    z, or a second-order term of z(w) left out of the colouring (the release step's
    torques, the narrowing's numbers, the two-phase's times), shows as a wrong entry."""
    job, x, result, m = vault
    torques = problem.node_basis(job).to_torques(x)
    n, ib, tb, T, _ = exact.vault_times(job, torques)
    space = exact.free_space(job, result.release_time_s)
    u = space.coordinates(torques)
    mf = exact.model(BENCHMARK, exact.Free(space), job.bounds)
    nu, ibu, _, Tu, _ = exact.vault_times(job, space.controls(u))
    fine = exact.Grid(m, n, ib, fine=8)
    two = exact.TwoPhase(m, round(tb / m.dt), round((T - tb) / m.dt), 200.0)
    free_grid = exact.Grid(mf, nu, ibu)
    Tf = fine.lbw[-10 * fine.Nf - 1] + 1e-3
    cases = [(exact.Grid(m, n, ib), lambda pb: pb.guess(x, T)),
             (fine, lambda pb: pb.guess(x, T, Tf)),
             (two, lambda pb: pb.guess(x, tb, T)),
             (free_grid, lambda pb: pb.guess(u, Tu))]
    rng = np.random.default_rng(7)
    for pb, guess in cases:
        w = guess(pb)
        assert np.all(np.isfinite(w))
        lam_g = rng.normal(size=pb.g.shape[0])
        ours = exact.block_hessian(pb)(w, [], 0.7, lam_g).full()
        theirs = exact.hessian(pb.w, pb.f, pb.g)(w, [], 0.7, lam_g).full()
        assert np.count_nonzero(theirs) > 10 * w.size
        assert np.max(np.abs(np.triu(ours) - np.triu(theirs))) <= \
            HESSIAN_RTOL * np.max(np.abs(theirs)), type(pb).__name__


def test_bend_rows_are_the_nearly_equal_dips_of_the_chord():
    chord = np.array([4.3, 4.0, 3.5, 3.1000, 3.2, 3.3, 3.1005, 3.4, 3.9, 4.3])
    assert exact.bend_rows(chord, 1e-3) == [3, 6]
    assert exact.bend_rows(chord, 1e-4) == [3]


def test_exact_derivatives_are_a_setting_checked_by_name(tmp_path):
    """A wrong value is refused naming the field; a job the transcription cannot
    model (a muscle job) is refused at loading, with what it needs."""
    with pytest.raises(ConfigError, match="optimizer.direct_derivatives: must be one of"):
        Settings(direct_derivatives="analytic")
    with pytest.raises(ConfigError, match="optimizer.direct_tighten: must be one of"):
        Settings(direct_tighten="never")
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\nactuators = "muscle"\n\n[optimizer]\n'
                    'method = "direct"\ndirect_derivatives = "exact"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r'optimizer.direct_derivatives: "exact" needs a '
                                          r'torque-actuated vaulter'):
        load_job(path)
    assert exact.supported(Job(settings=EXACT)) is None


def test_the_exact_settings_leave_other_digests_alone():
    """The default ("differences") is not part of a job's identity, so checkpoints and
    sweeps of earlier jobs resume; choosing "exact" changes it."""
    base = Job(settings=Settings(method="direct"))
    assert "direct_derivatives" not in base.identity_dict()["optimizer"]
    assert base.replace_settings(direct_derivatives="exact").digest() != base.digest()


def test_free_knots_after_the_release_leave_the_solve_alone(vault):
    """Knots no step depends on (those after the release step, kept for later rounds)
    are fixed at their start, so that IPOPT's path is the one without them: more of them
    leave every iterate of a grid solve the same. (Free variables there moved IPOPT's
    path through its barrier's average: a free-controls job then ended elsewhere.)"""
    job, x, result, _ = vault
    torques = problem.node_basis(job).to_torques(x)
    answers = []
    for extra in (0, KNOTS_AFTER):
        space = exact.free_space(job, result.release_time_s)
        space = free.FreeSpace(space.knots + extra, space.step_s, space.scales_Nm)
        u = space.coordinates(torques)
        m = exact.model(BENCHMARK, exact.Free(space), job.bounds)
        n, ib, _, T, _ = exact.vault_times(job, space.controls(u))
        pb = exact.Grid(m, n, ib)
        assert len(pb.fixed) >= 3 * extra
        w, _, rec = exact.solve_ipopt(job, pb, pb.guess(u, T), FEW_ITERATIONS, None, None)
        assert rec["iterations"] == FEW_ITERATIONS
        k = space.knots
        knots = w[:3 * k].reshape(3, k)[:, :space.knots - extra]
        answers.append((knots, w[3 * k:]))
    (k0, rest0), (k1, rest1) = answers
    assert np.array_equal(k0, k1) and np.array_equal(rest0, rest1)


def test_the_pull_rows_measure_the_knots_distance_from_the_poly6_profiles(vault):
    """`exact.pull_rows`: zero at a poly6's samples; a knot moved by d off them by
    d·sqrt(1 − h), h its leverage in the least-squares poly6 fit (an independent
    computation); the knots after the range not in it; and a grid with the rows holds
    them within ±ε, after all its other rows."""
    job, x, result, _ = vault
    space = exact.free_space(job, result.release_time_s)
    until = result.release_time_s + space.step_s
    R = exact.pull_rows(space, until)
    u = space.coordinates(problem.node_basis(job).to_torques(x))
    assert np.max(np.abs(R @ u)) < POLY6_SAMPLES_ATOL
    t = np.arange(space.knots) * space.step_s
    kept = np.flatnonzero(t <= until + 1e-12)
    A = np.vander(t[kept], 7)
    hat = A @ np.linalg.pinv(A)
    for joint, i in ((0, 3), (1, len(kept) // 2), (2, len(kept) - 1)):
        v = u.copy()
        v[joint * space.knots + kept[i]] += 0.01
        assert np.linalg.norm(R @ (v - u)) == pytest.approx(0.01 * np.sqrt(1 - hat[i, i]),
                                                             rel=1e-9)
    after = [j * space.knots + k for j in range(3) for k in range(kept[-1] + 1, space.knots)]
    assert after and not np.any(R[:, after])
    m = exact.model(BENCHMARK, exact.Free(space), job.bounds)
    n, ib, _, T, _ = exact.vault_times(job, space.controls(u))
    v = u + 0.01 * np.sin(np.arange(u.size))
    pb = exact.Grid(m, n, ib, pull=(R, 0.05))
    g = np.array(ca.Function("g", [pb.w], [pb.g])(pb.guess(v, T))).ravel()
    rows = R.shape[0]
    assert np.allclose(g[-rows:], R @ v, atol=1e-12, rtol=0)
    assert np.all(pb.lbg[-rows:] == -0.05) and np.all(pb.ubg[-rows:] == 0.05)


def test_a_spent_budget_returns_the_best_stage_so_far(vault):
    """direct_iterations bounds a start's iterations over all its stages; the answer is
    the best stage answer simulated again, and a start that does not vault is refused
    with the simulator's reason."""
    job, x, _, _ = vault
    few = job.replace_settings(direct_iterations=4)
    ticks = []
    o = exact.solve_start(few, x, on_iteration=ticks.append)
    assert o.iterations == sum(st.iterations for st in o.stages) <= 4
    assert len(ticks) >= o.iterations  # IPOPT also calls back at each start point
    assert o.stages[0].name == "two-phase, hand to 200 N m"
    assert o.x is not None and np.isfinite(o.height_m)
    worse = exact.solve_start(few, np.full(21, -2.0))
    assert worse.x is None and "does not complete a vault" in worse.message


def test_a_start_begun_and_finished_apart_is_the_start_solved_whole(vault):
    """`solve_start` is `finish_start` of `begin_start`, the two parts in separate
    calls (a pool runs them in any worker), bit for bit, and so on two threads; a start
    finished as dropped keeps its two-phase answer, stages and iterations, its message
    naming why."""
    job, x, _, _ = vault
    few = job.replace_settings(direct_iterations=2 * FEW_ITERATIONS)
    whole = exact.solve_start(few, x)
    begun = exact.begin_start(few, x)
    assert begun.ended is None and np.isfinite(begun.height_m)
    assert begun.converged == whole.stages[0].converged
    assert [st.name for st in begun.stages] == ["two-phase, hand to 200 N m"]
    apart = exact.finish_start(few, begun)
    assert apart.height_m == whole.height_m and np.array_equal(apart.x, whole.x)
    two = exact.finish_start(few, begun, threads=2)  # (the cores a dropped start leaves)
    assert np.array_equal(two.x, apart.x) and two.height_m == apart.height_m
    assert [st.iterations for st in apart.stages] == [st.iterations for st in whole.stages]
    stopped = exact.finish_start(few, begun, dropped="dropped: a reason")
    assert stopped.message.startswith("dropped: a reason (its answer: ")
    assert stopped.stages == tuple(begun.stages)
    assert stopped.height_m == begun.height_m
    assert stopped.iterations == few.settings.direct_iterations - begun.left
    assert stopped.wall_s >= begun.spent_s
    nowhere = exact.begin_start(few, np.full(21, -2.0))
    assert "does not complete a vault" in nowhere.ended
    assert "does not complete a vault" in exact.finish_start(few, nowhere).message


def _begun(height, x, converged=True):
    return exact.Begun(np.zeros(21), np.asarray(x, dtype=float), height, 100, 1.0, [], [],
                       converged=converged)


def test_the_direct_phase_drops_starts_far_below_or_at_another_starts_answer():
    """`exact.dropped`: a start more than DROP_BELOW below the highest two-phase answer
    goes no further, as does one at an answer of a start before it (height and
    coordinates both within their tolerances); one just inside either keeps going, as
    does a start without a two-phase answer or with one IPOPT did not converge on, which
    is no one's top either."""
    x = np.linspace(-1.0, 1.0, 21)
    top = 9.1
    far = top * (1 - exact.DROP_BELOW) - 1e-3
    near = top * (1 - exact.DROP_BELOW) + 1e-3
    out = exact.dropped([_begun(near, x + 1.0), _begun(top, x), _begun(far, x - 1.0),
                         _begun(float("nan"), x)])
    assert out[0] is None and out[1] is None and out[3] is None
    assert "below start 2's 9.1000 m" in out[2]
    same = top * (1 - 0.5 * exact.SAME_HEIGHT)
    moved = x.copy()
    moved[4] += 0.5 * exact.SAME_COORDINATES
    apart = x.copy()
    apart[4] += 2 * exact.SAME_COORDINATES
    out = exact.dropped([_begun(top, x), _begun(same, moved), _begun(same, apart),
                         _begun(top * (1 - 2 * exact.SAME_HEIGHT), moved)])
    assert out[0] is None and "the answer of start 1" in out[1]
    assert out[2] is None and out[3] is None
    # (a start is no duplicate of one that goes no further itself)
    out = exact.dropped([_begun(top, x + 1.0), _begun(far, x), _begun(far, x)])
    assert out[0] is None and "below" in out[1] and "below" in out[2]
    assert exact.dropped([_begun(top, x), _begun(float("nan"), x)]) == [None, None]
    ended = dataclasses.replace(_begun(top, x), ended="the start does not complete a vault")
    assert exact.dropped([ended, _begun(far, x)]) == [None, None]
    # (an answer IPOPT did not converge on is no evidence, for the start or against it)
    assert exact.dropped([_begun(top, x), _begun(far, x - 1.0, converged=False)]) == [None, None]
    assert exact.dropped([_begun(top, x, converged=False), _begun(far, x - 1.0)]) == [None, None]


@pytest.mark.slow
def test_the_compiled_steps_are_the_virtual_machines(vault, monkeypatch, tmp_path):
    """The steps compiled to C (`exact._compiled`, into a fresh cache) give the grid
    transcription's Jacobian and Hessian of the virtual machine's, to rounding."""
    job, x, _, _ = vault
    n, ib, _, T, _ = exact.vault_times(job, problem.node_basis(job).to_torques(x))
    out = []
    for compiled in ("0", "1"):
        monkeypatch.setenv("MJVAULT_EXACT_COMPILED", compiled)
        monkeypatch.setenv("MJVAULT_CACHE_DIR", str(tmp_path))
        exact.model.cache_clear()
        m = exact.model(job.scenario, exact.Poly6(problem.node_basis(job)), job.bounds)
        stage = m.stage("grid")[0]
        assert (stage.class_name() == "External") == (compiled == "1")
        pb = exact.Grid(m, n, ib)
        w = pb.guess(x, T)
        lam = ca.MX.sym("lam", pb.g.shape[0])
        l0 = np.random.default_rng(5).normal(size=pb.g.shape[0])
        J = ca.Function("J", [pb.w], [ca.jacobian(pb.g, pb.w)])(w)
        H = ca.Function("H", [pb.w, lam], [ca.hessian(pb.f + ca.dot(lam, pb.g), pb.w)[0]])(w, l0)
        out.append((np.array(J), np.array(H)))
    exact.model.cache_clear()
    for a, b in zip(*out):
        assert np.max(np.abs(a - b)) <= 1e-12 * (1.0 + np.max(np.abs(a)))


@pytest.mark.slow
def test_a_benchmark_search_start_reaches_the_one_optimum():
    """A start of the benchmark search (seed 61's first, 5.2 m infeasible) is taken to
    the optimum the benchmark job reaches from every seed (docs/notes/direct-method.md;
    with one direct start, 38 of 40 untuned seeds), feasible by
    single shooting, the transcription and the re-simulation within 1e-8 m."""
    x0 = np.array(json.loads(STARTS.read_text())["seed61-0"])
    job = Job(settings=dataclasses.replace(EXACT, direct_iterations=3000))
    o = exact.solve_start(job, x0, threads=2)
    assert o.feasible and o.max_violation <= constraints.FEASIBILITY_TOL
    assert o.height_m == pytest.approx(9.1092360, abs=1e-6)
    assert abs(o.height_m - o.transcription_height_m) < VALUE_ATOL


@pytest.mark.slow
def test_a_start_whose_grid_round_stepped_far_from_its_dynamics_reaches_the_optimum():
    """Seed 183's search vault (its first direct start): with IPOPT's default filter its
    first grid round took a step to defects of 300 and ran 263 iterations of restoration
    (584 s) to an infeasible answer, so the run ended at the search's 6.284 m; with trial
    points kept within exact.THETA_MAX_FACT of the stage start's violation it reaches the
    one optimum."""
    x0 = np.array(json.loads(STARTS.read_text())["seed183-0"])
    job = Job(settings=EXACT)
    o = exact.solve_start(job, x0, threads=2)
    assert o.feasible and o.max_violation <= constraints.FEASIBILITY_TOL
    assert o.height_m == pytest.approx(9.1092360, abs=1e-6)
    assert not any(st.name.startswith("grid") and st.iterations > 200 for st in o.stages)


@pytest.mark.slow
def test_an_optimum_of_the_grid_gives_way_to_one_converged_at_the_step():
    """Off the benchmark (an 80 kg vaulter, a sweep point) the grid rounds from the
    search's vault end at an optimum of the 10 ms grid (7.7981 m, +1.08 mm at a quarter
    step, so the result was the search's 6.3637 m vault); the accuracy rounds take it to
    a vault whose height moves by less than the step check's 1 mm, feasible by single
    shooting and above that grid optimum's neighbourhood (7.8182 m compiled)."""
    x0 = np.array(json.loads(STARTS.read_text())["mass80-0"])
    job = Job(scenario=BENCHMARK.replace(body_mass_kg=80.0),
              settings=dataclasses.replace(EXACT, direct_iterations=3000))
    o = exact.solve_start(job, x0, threads=2)
    assert o.feasible and o.max_violation <= constraints.FEASIBILITY_TOL
    assert any(st.name.startswith("accuracy") for st in o.stages)
    torques = problem.node_basis(job).to_torques(o.x)
    assert abs(problem.check_step(job.scenario, torques).height_change_m) < 1e-3
    assert o.height_m > 7.7


def test_free_torques_files_round_trip_and_are_refused_by_field():
    from mjvault.core.controls import TorquesError
    from mjvault.optimize.free import NodeTorques

    nodes = NodeTorques(0.05, (1.0, -2.0, 3.0), (0.0, 4.0, 0.0), (5.0, 0.0, -6.0))
    assert NodeTorques.from_json_dict(nodes.to_json_dict()) == nodes
    assert nodes.largest_torques_Nm(0.05) == (2.0, 4.0, 5.0)
    assert nodes.largest_torques_Nm(1.0) == (3.0, 4.0, 6.0)
    bad = nodes.to_json_dict()
    bad["knots"]["hip"] = [1.0, 2.0]
    with pytest.raises(TorquesError, match="knots.hip"):
        NodeTorques.from_json_dict(bad)
    with pytest.raises(TorquesError, match="step_s"):
        NodeTorques.from_json_dict({**nodes.to_json_dict(), "step_s": -1})


def test_free_controls_are_a_setting_of_the_exact_direct_method(tmp_path):
    with pytest.raises(ConfigError, match='optimizer.controls: "free" needs method = "direct"'):
        Settings(controls="free")
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\nmethod = "direct"\n'
                    'direct_derivatives = "exact"\ncontrols = "free"\nfree_step_s = 0.015\n',
                    encoding="utf-8")
    with pytest.raises(ConfigError, match="optimizer.free_step_s: must be a whole number"):
        load_job(path)
    assert "controls" not in Job().identity_dict()["optimizer"]


def test_the_pull_is_a_setting_of_the_exact_direct_method_that_leaves_other_digests_alone():
    with pytest.raises(ConfigError, match='optimizer.pull: true needs method = "direct"'):
        Settings(pull=True)
    with pytest.raises(ConfigError, match="optimizer.pull: must be true or false"):
        Settings(method="direct", direct_derivatives="exact", pull=1)
    base = Job().replace_settings(method="direct", direct_derivatives="exact")
    assert "pull" not in base.identity_dict()["optimizer"]
    pulled = base.replace_settings(pull=True)
    # (the free solve's knot step matters once the free solve runs for poly6 jobs too)
    assert {"pull", "free_step_s"} <= set(pulled.identity_dict()["optimizer"])
    assert pulled.digest() != base.digest()


@pytest.mark.slow
def test_a_free_controls_job_writes_torques_that_simulate_reproduces(tmp_path):
    """controls = "free": after the direct phase the free solve starts from the poly6
    vault (a search start's, 5.29 m, CMA-ES kept near it); result.json carries both heights, torques.json the free knots where they
    are feasible, and `mjvault simulate` reproduces the height from that file. (On
    CasADi's virtual machine with `exact.block_hessian` the free solve's grid rounds walk
    the bend row a row a round; within 500 IPOPT iterations, seven rounds, to a vault
    converged at the step (9.3231 m, −0.36 mm at a quarter step); a budget of 150 cut its
    third round, its best answer an optimum of the grid (2.1 m lower at a quarter step, so
    the result was the poly6 vault), and 300 its fourth, at +0.70 mm.)"""
    from mjvault import cli
    from mjvault.optimize.search import optimize

    x0 = np.array(json.loads(STARTS.read_text())["seed61-0"])
    job_file = tmp_path / "job.toml"
    job_file.write_text(
        '[scenario]\nbase = "benchmark"\n\n[optimizer]\nworkers = 1\npopsize = 4\n'
        'restarts = 0\nseed_evaluations = 8\nscreen_evaluations = 8\nevaluations = 0\n'
        'sigma0 = 0.001\nmethod = "direct"\ndirect_derivatives = "exact"\ndirect_from = "search"\n'
        'direct_starts = 1\ndirect_iterations = 500\ncontrols = "free"\n', encoding="utf-8")
    job = load_job(job_file)
    start = problem.node_basis(job).to_torques(x0)
    result = optimize(job, initial_torques=start)
    outcome, _, poly6_height = result.free
    assert poly6_height >= problem.vault(BENCHMARK, start).height_m - 1e-9
    assert outcome.feasible and outcome.height_m > poly6_height
    assert result.height_m == pytest.approx(outcome.height_m, abs=1e-12)
    from mjvault.io import rundir

    run = tmp_path / "run"
    run.mkdir()
    rundir.write_optimization(run, job=job, result=result)
    record = json.loads((run / "result.json").read_text())
    assert record["free"]["chosen"] and record["torques"]["basis"] == "free"
    assert record["free"]["gap_m"] == pytest.approx(outcome.height_m - poly6_height)
    again = tmp_path / "again"
    assert cli.main(["simulate", str(job_file), "--torques", str(run / "torques.json"),
                     "--out", str(again)]) == 0
    height = json.loads((again / "result.json").read_text())["height_m"]
    assert abs(height - record["height_m"]) < 1e-6



# --- a problem whose optimum is known ---------------------------------------------------

GRAVITY = 9.81
# A bead from rest at the origin to (1 m, −1 m): on the cycloid to it the bead is still
# descending at the end (φ ≈ 2.41 rad < π), in T* ≈ 0.583 s.
BEAD_END = (1.0, -1.0)
BEAD_KNOT_S = 0.05  # the angle piecewise linear between knots, as free controls are
# The answer is the optimum of RK4 on 10 ms steps, a problem O(h⁴) from the bead's: its
# time measured 1.1e-10 s from T*, its knots 1.0e-7 rad from ω t. 100 × those: a last
# step 0.1 % too long (8 µs) moves the time by 2.9e-6 s and fails.
BEAD_TIME_ATOL = 1e-8
BEAD_ANGLE_ATOL = 1e-5


def cycloid(xb, zb):
    """The brachistochrone to (xb, zb) (zb < 0): the time, and ω of its angle from the
    vertical θ(t) = ω t. The cycloid x = r(φ − sin φ), z = −r(1 − cos φ), φ = t √(g/r)
    (Bernoulli 1696)."""
    from scipy.optimize import brentq

    phi = brentq(lambda p: (p - np.sin(p)) / (1 - np.cos(p)) - xb / -zb, 1e-6, 2 * np.pi - 1e-6)
    r = -zb / (1 - np.cos(phi))
    return phi * np.sqrt(r / GRAVITY), np.sqrt(GRAVITY / r) / 2


def test_the_transcription_finds_the_brachistochrone():
    """The vault's transcription (`exact.shooting` of RK4 steps, `release_steps` and
    `release_bounds`: full steps then a last one to a release whose time is a variable,
    reached in rounds that move the step count where the release sits at its bound; IPOPT
    with `exact.ipopt_options`) on a problem with a closed-form optimum: a bead sliding
    without friction, its path's angle from the vertical θ the control, from rest to a
    point in the least time. The optimum is the cycloid, θ(t) = ω t (linear, so the
    piecewise-linear controls hold it): the answer's time and angles are its."""
    from mjvault.core.rk4 import rk4_step

    dt = BENCHMARK.timestep_s
    T_star, omega = cycloid(*BEAD_END)

    def f(y, th):
        return ca.vertcat(y[2] * ca.sin(th), -y[2] * ca.cos(th), GRAVITY * ca.cos(th))

    yp, y, xs, t0, h = (ca.SX.sym(n, k) for n, k in (("yp", 3), ("y", 3), ("xs", 3),
                                                       ("t0", 1), ("h", 1)))

    def angle(t, xs):  # knots left, right and the left knot's time
        return xs[0] + (t - xs[2]) / BEAD_KNOT_S * (xs[1] - xs[0])

    step = rk4_step(lambda t, yy: f(yy, angle(t, xs)), t0, yp, h)
    stage = ca.Function("bead", [yp, y, xs, t0, h], [y - step])
    advance = ca.Function("advance", [yp, xs, t0, h], [step])

    def transcription(n, knots):
        th, T, Ys = ca.MX.sym("th", knots), ca.MX.sym("T"), ca.MX.sym("Y", 3, n + 1)
        t0s = np.arange(n + 1) * dt
        left = np.floor(t0s / BEAD_KNOT_S + 1e-9).astype(int)
        cols = ca.vertcat(th[left].T, th[left + 1].T, ca.DM(left * BEAD_KNOT_S).T)
        out = exact.shooting(stage, np.zeros(3), Ys, cols, ca.DM(t0s).T,
                             exact.release_steps(n, dt, T), [])
        g = ca.vertcat(ca.vec(out), Ys[0, -1] - BEAD_END[0], Ys[1, -1] - BEAD_END[1])
        lo, hi = exact.release_bounds(n, dt)
        return (ca.vertcat(th, T, ca.vec(Ys)), g, T,
                np.r_[np.full(knots, -exact.CONTROL_BOX), lo, np.full(3 * (n + 1), -np.inf)],
                np.r_[np.full(knots, exact.CONTROL_BOX), hi, np.full(3 * (n + 1), np.inf)])

    # Start: the straight line to the end (45°), its time from the constant acceleration.
    T = float(np.sqrt(2 * np.hypot(*BEAD_END) / (GRAVITY * np.cos(np.pi / 4))))
    n = int(np.floor(T / dt - 1e-9))
    th = None
    for _ in range(12):
        knots = int(np.floor(n * dt / BEAD_KNOT_S + 1e-9)) + 2
        th0 = np.full(knots, np.pi / 4) if th is None else np.interp(
            np.arange(knots) * BEAD_KNOT_S, np.arange(th.size) * BEAD_KNOT_S, th)
        w, g, obj, lbw, ubw = transcription(n, knots)
        ys, yk = [], np.zeros(3)
        for k in range(n + 1):
            hk = dt if k < n else min(max(T - n * dt, lbw[knots] - n * dt), dt)
            i = int(np.floor(k * dt / BEAD_KNOT_S + 1e-9))
            yk = np.array(advance(yk, [th0[i], th0[i + 1], i * BEAD_KNOT_S], k * dt,
                                  hk)).ravel()
            ys.append(yk)
        solver = ca.nlpsol("bead", "ipopt", {"x": w, "f": obj, "g": g},
                           exact.ipopt_options(exact.STAGE_ITERATIONS))
        sol = solver(x0=np.r_[th0, min(max(T, lbw[knots]), ubw[knots]), np.ravel(ys)],
                     lbx=lbw, ubx=ubw, lbg=0, ubg=0)
        assert solver.stats()["success"], solver.stats()["return_status"]
        x = np.array(sol["x"]).ravel()
        th, T = x[:knots], float(x[knots])
        move = int(T > ubw[knots] - 1e-9) - int(T < lbw[knots] + 1e-9)
        if not move:
            break
        n += move
    else:
        pytest.fail("the release step did not settle in 12 rounds")
    assert abs(T - T_star) <= BEAD_TIME_ATOL, (T, T_star)
    used = np.arange(knots) * BEAD_KNOT_S <= T  # knots inside the slide
    assert np.max(np.abs(th[used] - omega * np.arange(knots)[used] * BEAD_KNOT_S)) \
        <= BEAD_ANGLE_ATOL


@pytest.mark.parametrize("iterations, rounds", [(0, 2), (3, exact.GRID_ROUNDS)])
def test_grid_rounds_that_come_back_unmoved_to_the_grid_before_stop(monkeypatch, iterations,
                                                                    rounds):
    """Where a round leaves its start unmoved and its answer sends it back to the grid of
    the round before, which sent it here, the rounds stop: from the same point that grid
    repeats itself (a walk cycled between 104 and 105 steps at 0 iterations a round).
    A round that moved goes on, to GRID_ROUNDS. Transcription and solver are stand-ins:
    what is checked is the rounds' bookkeeping."""
    grids = []

    class StandIn:
        def __init__(self, m, n, ib, threads=1, fine=None, pull=None):
            self.m, self.n, self.ib = m, n, ib
            grids.append(n)

        def warm(self, before, rec):
            return None

        def guess(self, u, T):
            return np.r_[u, T]

        def split(self, w):
            return w[:-1], float(w[-1])

        def moves(self, w, g):
            return (105 if self.n == 104 else 104), False  # the release at a step's end

    record = {"iterations": iterations, "wall_s": 0.0, "height_m": 9.0, "feasible": True,
              "converged": True, "released": True, "step_converged": True,
              "max_violation": 0.0, "transcription_height_m": 9.0, "defect": 0.0,
              "status": "Solve_Succeeded"}
    chord = 2.0 + np.abs(np.arange(110) - 60.0)  # one dip, at row 60
    controls = types.SimpleNamespace(dim=3, controls=lambda u: u)
    monkeypatch.setattr(exact, "model", lambda *a: types.SimpleNamespace(controls=controls))
    monkeypatch.setattr(exact, "Grid", StandIn)
    monkeypatch.setattr(exact, "vault_times", lambda job, c: (104, 60, 0.6, 1.045, chord))
    monkeypatch.setattr(exact, "solve_ipopt",
                        lambda job, pb, w0, *a: (np.asarray(w0), None, dict(record)))
    out, _ = exact.solve_free(Job(), example_torques())
    assert grids == ([104, 105, 104, 105, 104, 105, 104, 105][:rounds])
    assert out.feasible and out.height_m == 9.0
