"""Free controls: piecewise-linear knot torques, compiled and in Python, their local
support in the multiple-shooting cache, and their transcription's Jacobian."""

import json
import pathlib

import numpy as np
import pytest
from conftest import example_torques

from mjvault.core.scenario import BENCHMARK
from mjvault.core.sim import poleforce
from mjvault.core.sim.simulator import STEP_CHECK_LEDGER_FRACTION, Simulator
from mjvault.optimize import direct, free, problem
from mjvault.optimize.job import Job

JOB = Job()


def _random_knots(seed, knots=26, step=free.STEP_S):
    rng = np.random.default_rng(seed)
    scales = np.array([200.0, 150.0, 100.0])[:, None]
    return free.NodeTorques(step, *(tuple(row) for row in rng.normal(size=(3, knots)) * scales))


def test_knot_torques_interpolate_linearly():
    """Against numpy's interpolation (an independent route), inside, at the knots and
    beyond both ends."""
    c = _random_knots(1)
    t = np.r_[-0.1, 0.0, np.linspace(0.001, 1.3, 257), c.step_s * 7, 5.0]
    knot_t = np.arange(c.knots) * c.step_s
    for j, name in enumerate(("hand", "shoulder", "hip")):
        got = np.array([c.torques(ti)[j] for ti in t])
        np.testing.assert_allclose(got, np.interp(t, knot_t, getattr(c, name)),
                                   rtol=1e-13, atol=1e-10)


@pytest.mark.skipif(not poleforce.compiled_dispatch(), reason="no compiled callback here")
def test_compiled_knot_torques_give_the_python_vault_to_the_bit():
    c = free.sample(example_torques(), free.STEP_S, 26)
    assert c.compiled() is not None
    fast = Simulator(BENCHMARK).run(c)
    slow = Simulator(BENCHMARK, compiled=False).run(c)
    assert fast.pole_released
    for name, col in slow.trajectory.items():
        assert np.array_equal(fast.trajectory[name], col), name


def test_an_interval_reads_only_the_knots_of_its_support():
    """Changing a knot outside an interval's support leaves its integration unchanged to
    the bit, and changing one inside does not (so the cache key cannot hide a change)."""
    torques = example_torques()
    start = problem.vault(JOB.scenario, torques)
    space = direct.free_space(JOB, start.release_time_s)
    model = direct.VaultModel(JOB, space, path_rows=10)
    u = space.coordinates(torques)
    tr = start.trajectory
    k0 = 20  # the interval 0.2–0.4 s from the recorded row at 0.2 s
    state = np.r_[[tr[n][k0] for n in ("arm_x_m", "arm_z_m", "arm_angle_rad",
                                       "shoulder_angle_rad", "hip_angle_rad", "arm_vx_mps",
                                       "arm_vz_mps", "arm_angvel_radps",
                                       "shoulder_angvel_radps", "hip_angvel_radps")]]
    t0, t1 = 0.2, 0.4
    inside = set(space.support(t0, t1).tolist())
    base = model.end_state(model.interval(1, state, u, t0, t1))
    outside = [i for i in range(space.dim) if i not in inside]
    assert outside and len(inside) < space.dim / 2
    for i in outside:
        ui = u.copy()
        ui[i] += 0.3
        assert np.array_equal(model.end_state(model.interval(1, state, ui, t0, t1)), base), i
    knot = space.knots + 6  # the shoulder's knot at 0.3 s
    assert knot in inside
    ui = u.copy()
    ui[knot] += 0.3
    assert not np.array_equal(model.end_state(model.interval(1, state, ui, t0, t1)), base)


def test_free_transcription_jacobian_against_central_differences():
    """A free-control column and a node-state column of the structured, cached Jacobian
    against central differences of whole points."""
    torques = example_torques()
    space = direct.free_space(JOB, problem.vault(JOB.scenario, torques).release_time_s)
    start_controls = space.controls(space.coordinates(torques))
    start = problem.vault(JOB.scenario, start_controls)
    ms, z0 = direct.transcribe(JOB, start, start_controls, space)
    assert ms.point(z0).defect < 1e-9  # the sampled torques' own vault: zero defects
    grad, jeq, _ = ms.jacobian(z0)
    nu = ms.layout.n_controls
    h = 1e-6
    for i in (3, space.knots + 10, 2 * space.knots + 15, nu + 4):
        e = np.zeros(len(z0))
        e[i] = h
        p, m = ms.point(z0 + e), ms.point(z0 - e)
        central = (p.eq - m.eq) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(central))))
        # As for poly6 (test_shooting): the O(h) term of forward differences.
        assert np.max(np.abs(jeq[:, i] - central)) <= 2e-3 * scale
        assert grad[i] == pytest.approx((p.f - m.f) / (2 * h), rel=2e-3, abs=1e-6)


# The notes' free-control vaults at sweep points poly6 leaves infeasible
# (docs/notes/sweep-points.md, "The four infeasible points"): their heights as the
# solves and `mjvault simulate` gave them. The simulator is deterministic; 1e-9 m allows
# the last bits of another compiler's callback.
NOTES_DATA = pathlib.Path(__file__).parents[1] / "docs" / "notes" / "data"
FREE_VAULTS = {"mass65": ("body_mass_kg", 65.0, 7.729263353505496),
               "stiffness2772": ("pole_stiffness_Nm2", 2772.0, 4.95097503482995)}


@pytest.mark.parametrize("name", sorted(FREE_VAULTS))
def test_the_free_vaults_of_the_notes_are_feasible(name):
    """Where poly6 found no feasible vault, the stored free-control torques give one,
    under the benchmark's bounds, at the height the notes report."""
    from mjvault.io.config import load_scenario

    field, value, height_m = FREE_VAULTS[name]
    scenario = load_scenario(NOTES_DATA / f"{name}.toml")
    assert getattr(scenario, field) == value
    torques = free.NodeTorques.from_json_dict(json.loads(
        (NOTES_DATA / f"{name}-free-torques.json").read_text(encoding="utf-8")))
    vault = problem.vault(scenario, torques)
    ev = problem.score(scenario, vault, JOB.bounds)
    assert vault.pole_released and ev.feasible, ev.max_violation
    assert abs(ev.height_m - height_m) <= 1e-9


# The highest free-control benchmark vault known (docs/notes/sweep-points.md, "The
# benchmark with free controls from other starts"), as the solve and `mjvault simulate`
# gave it; 1e-9 m as above.
HIGHEST_FREE_BENCHMARK_M = 9.629991688638704


def test_the_highest_free_benchmark_vault_is_feasible_and_converged_at_the_step():
    """The stored free vault the notes and RESULTS quote as the free top known (the poly6
    gap's lower bound): feasible under the benchmark's bounds, at its height, its height
    moving by under 1 mm and its ledger closing within 0.1 % at a quarter step."""
    torques = free.NodeTorques.from_json_dict(json.loads(
        (NOTES_DATA / "benchmark-free-torques.json").read_text(encoding="utf-8")))
    vault = problem.vault(BENCHMARK, torques)
    ev = problem.score(BENCHMARK, vault, JOB.bounds)
    assert vault.pole_released and ev.feasible, ev.max_violation
    assert abs(ev.height_m - HIGHEST_FREE_BENCHMARK_M) <= 1e-9
    check = problem.check_step(BENCHMARK, torques)
    assert abs(check.height_change_m) < problem.STEP_CHECK_HEIGHT_M
    assert check.residual_fraction < STEP_CHECK_LEDGER_FRACTION


# The highest poly6 benchmark vault known (docs/notes/direct-method.md, "A higher poly6
# vault, from the free top"): the free top pulled into the poly6 subspace, then solved
# as the poly6 job; its height as the solve and `mjvault simulate` gave it; 1e-9 m as
# above. The benchmark job reaches 9.1092361 m from every seed, 0.232 m lower.
HIGHEST_POLY6_BENCHMARK_M = 9.341335008295387
BENCHMARK_JOB_OPTIMUM_M = 9.1092361


def test_the_highest_poly6_benchmark_vault_is_feasible_and_converged_at_the_step():
    """The stored poly6 vault RESULTS quotes as the poly6 top known: feasible under the
    benchmark's bounds, at its height, above the job's optimum, converged at the step."""
    from mjvault.core.controls import Poly6Torques

    torques = Poly6Torques.from_json_dict(json.loads(
        (NOTES_DATA / "benchmark-poly6-torques.json").read_text(encoding="utf-8")))
    vault = problem.vault(BENCHMARK, torques)
    ev = problem.score(BENCHMARK, vault, JOB.bounds)
    assert vault.pole_released and ev.feasible, ev.max_violation
    assert abs(ev.height_m - HIGHEST_POLY6_BENCHMARK_M) <= 1e-9
    assert ev.height_m > BENCHMARK_JOB_OPTIMUM_M + 0.2
    check = problem.check_step(BENCHMARK, torques)
    assert abs(check.height_change_m) < problem.STEP_CHECK_HEIGHT_M
    assert check.residual_fraction < STEP_CHECK_LEDGER_FRACTION


# The free job's release at the benchmark (seed 1, 0.9937 s) and a knot: the window
# `exact.solve_pulled` fits its last answer on.
PULLED_FIT_UNTIL_S = 1.0436693164926143


def test_a_poly6_solve_from_a_pulled_free_vault_reaches_the_highest_poly6_vault():
    """`exact.poly6_from_free` from the benchmark's pull answer (free knots 0.0155 of the
    bounds off the poly6 profiles, 9.3341 m; docs/notes/data/
    benchmark-pulled-free-torques.json): the fit's coefficients with the free vault's
    states walk to the highest poly6 vault known, converged at the step. Its accuracy
    round starts on its answer's own bend row: on the simulator's smallest chord's row
    (76, where the two rows' chords are equal) it missed the hand bound by 0.42 and the
    answer was a lower vault (9.3230 m)."""
    pytest.importorskip("casadi")
    from mjvault.optimize import exact
    from mjvault.optimize.job import load_job

    job = load_job(NOTES_DATA.parents[2] / "optimize" / "benchmark.toml")
    knots = free.NodeTorques.from_json_dict(json.loads(
        (NOTES_DATA / "benchmark-pulled-free-torques.json").read_text(encoding="utf-8")))
    space = free.FreeSpace(len(knots.hand), knots.step_s,
                           problem.node_basis(job).scales_Nm)
    m = exact.model(job.scenario, exact.Free(space), job.bounds)
    out = exact.poly6_from_free(job, m, space.coordinates(knots), PULLED_FIT_UNTIL_S)
    assert out.feasible and out.success, out.message
    torques = problem.node_basis(job).to_torques(out.x)
    check = problem.check_step(job.scenario, torques)
    assert abs(check.height_change_m) < problem.STEP_CHECK_HEIGHT_M
    # (IPOPT's tolerance: the stored vault is the same optimum, from another route)
    assert abs(out.height_m - HIGHEST_POLY6_BENCHMARK_M) < 1e-6


def test_the_free_solve_starts_from_the_least_violating_poly6_answer_where_none_is_feasible():
    # At a point where the poly6 job ends infeasible, free controls may still vault
    # feasibly (stiffness 2 772 N m², 65 kg): the free phase starts from the direct
    # answer nearest to feasible, not from nothing.
    from mjvault.optimize.search import free_start
    from mjvault.optimize.state import SearchState

    def outcome(x, height, violation):
        return direct.Outcome(x=x, height_m=height, transcription_height_m=height,
                              feasible=False, max_violation=violation, defect=0.0,
                              success=False, message="", iterations=1, wall_s=0.0)

    a, b, c = (np.full(21, v) for v in (0.1, 0.2, 0.3))
    state = SearchState(digest="")
    assert free_start(state) is None  # nothing searched: nothing to start from
    state.direct = (outcome(a, 5.0, 0.3), outcome(None, np.nan, np.inf),
                    outcome(b, 5.7, 0.19), outcome(c, np.nan, 0.01))  # c: no vault
    assert free_start(state) is b
    state.best_feasible_x = c  # a feasible poly6 vault is the start wherever there is one
    assert free_start(state) is c


def test_a_free_answer_is_the_result_only_where_its_height_is_converged_at_the_step():
    """A free solve can end at an optimum of the 10 ms grid: feasible there, metres lower
    at a quarter step (the stored 9.6513 m answer, 2.35 m lower). The result keeps a free
    answer only where its step check passes, as every direct answer (`free_answer`);
    the 9.6300 m vault, converged at the step, is kept."""
    from mjvault.optimize.search import free_answer

    job = JOB.replace_settings(method="direct", direct_derivatives="exact", controls="free")
    space_of = {}
    for name in ("benchmark-free-torques.json", "benchmark-free-grid-optimum-torques.json"):
        knots = free.NodeTorques.from_json_dict(json.loads(
            (NOTES_DATA / name).read_text(encoding="utf-8")))
        space = free.FreeSpace(knots.knots, knots.step_s, problem.node_basis(job).scales_Nm)
        ev = problem.evaluate(BENCHMARK, knots, job.bounds)
        assert ev.feasible, (name, ev.max_violation)  # both feasible on the 10 ms grid
        space_of[name] = (space, space.coordinates(knots), ev.height_m)

    def solve(name, feasible=True):
        space, x, height = space_of[name]
        return (direct.Outcome(x=x, height_m=height, transcription_height_m=height,
                               feasible=feasible, max_violation=0.0, defect=0.0, success=True,
                               message="", iterations=1, wall_s=0.0), space, 9.1)

    kept = free_answer(job, solve("benchmark-free-torques.json"))
    assert kept is not None and kept.knots == space_of["benchmark-free-torques.json"][0].knots
    grid_optimum = solve("benchmark-free-grid-optimum-torques.json")
    change = problem.check_step(BENCHMARK, grid_optimum[1].controls(grid_optimum[0].x))
    assert change.height_change_m < -1.0  # the premise: metres lower at a quarter step
    assert free_answer(job, grid_optimum) is None
    assert free_answer(job, solve("benchmark-free-torques.json", feasible=False)) is None
    assert free_answer(job, ()) is None  # no free solve
