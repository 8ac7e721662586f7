"""The whole optimisation (mjvault.optimize.search) and `mjvault optimize`, run for real.

The transitions between its phases are tested on their own in test_phases.py.

Small budgets keep this file fast; they are far from converged, which does not matter:
what is tested is that a run completes, that its result does not depend on the number
of worker processes or on being killed and resumed, and that what it writes reproduces.
"""

import contextlib
import csv
import dataclasses
import io as text_io
import json
import math
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest
from tolerances import REPRODUCED_HEIGHT_ATOL_M

import mjvault
from mjvault.core.controls import Poly6Torques
from mjvault.io.config import ConfigError
from mjvault.optimize import polish, problem
from mjvault.optimize.checkpoint import CHECKPOINT_FILE, CheckpointError
from mjvault.optimize.constraints import FEASIBILITY_TOL
from mjvault.optimize.job import Job, load_job
from mjvault.optimize.search import optimize
from mjvault.optimize.slsqp import RESTORE_VIOLATION

REPO = Path(__file__).resolve().parents[1]
# Single shooting: the tests of the search and polish, and the job files that vary it.
BENCHMARK_TOML = REPO / "optimize" / "benchmark_single_shooting.toml"
EXACT_TOML = REPO / "optimize" / "benchmark.toml"  # the default: the exact direct method
PACKAGE_PARENT = str(Path(mjvault.__file__).resolve().parents[1])

# The benchmark with a bar window and power bounds wide enough that a few hundred
# evaluations find feasible vaults, so that the SLSQP phase runs too.
EASY_JOB = """\
[scenario]
base = "benchmark"

[optimizer]
seed = 1
workers = 2
popsize = 8
starts = 2
seed_evaluations = 192
screen_evaluations = 96
evaluations = 240
slsqp_iterations = 1
polish_starts = 2
# A small first step: the few hundred evaluations stay near the tracker seed.
sigma0 = 0.05

[bounds]
bar_x_min_m = -2.0
bar_x_max_m = 2.0
shoulder_power_W = false
hip_power_W = false
"""

RESULT_FIELDS = ("torques", "height_m", "feasible", "max_violation", "constraints",
                 "evaluations", "wall_s", "seed", "stop_reason", "release_time_s", "apex_x_m",
                 "vault", "step_check", "history", "polish_starts")
# The columns of history.csv (README, `mjvault optimize`).
HISTORY_COLUMNS = ("phase", "start", "generation", "polish_start", "evaluations",
                   "best_height_m", "height_m", "max_violation", "best_penalised_m", "sigma",
                   "allowance", "slsqp_runs", "restored", "passed_over", "wall_s")
CMAES_PHASES = ("seed", "screen", "cmaes")


def cli(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "mjvault", *map(str, args)], cwd=cwd,
                          env=subprocess_env(), stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=timeout, check=False)


def subprocess_env():
    env = {k: v for k, v in os.environ.items() if k != "MJVAULT_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [PACKAGE_PARENT, env.get("PYTHONPATH")]))
    return env


def same_ignoring_wall_time(a: dict, b: dict):
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k != "wall_s"}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    assert strip(a) == strip(b)


def history_without_wall_time(run_dir: Path) -> list[dict]:
    text = (run_dir / "history.csv").read_text(encoding="utf-8")
    rows = list(csv.DictReader(text_io.StringIO(text)))
    for row in rows:
        row.pop("wall_s")
    return rows


def comparable(result):
    """An OptimizeResult without its wall times (NaN made comparable)."""
    def clean(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v
    history = [{k: clean(v) for k, v in dataclasses.asdict(row).items() if k != "wall_s"}
               for row in result.history]
    return (result.torques, result.height_m, result.feasible, result.max_violation,
            result.constraints, result.evaluations, result.seed, result.stop_reason,
            result.release_time_s, result.apex_x_m, result.vault.summary(), result.step_check,
            [x.tolist() for x in result.polish_starts], history)


@pytest.fixture(scope="module")
def easy_job_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("job") / "easy.toml"
    path.write_text(EASY_JOB, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference_run(easy_job_file, tmp_path_factory):
    """An uninterrupted `mjvault optimize` of EASY_JOB."""
    out = tmp_path_factory.mktemp("reference") / "run"
    proc = cli("optimize", easy_job_file, "--out", out, "--quiet", cwd=out.parent)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    return out


# --- polish starts and the choice of the result -----------------------------------------

def test_polish_candidates_are_the_highest_distinct_near_feasible_vaults():
    cands = polish.Candidates()
    far = np.full(21, 1.0)
    cands.note(9.0, 2 * RESTORE_VIOLATION, far)  # too far outside
    cands.note(float("nan"), 0.0, far)  # no height
    assert cands.entries == []
    near = 0.5 * polish.CANDIDATE_DISTINCT
    cands.note(7.0, 0.0, np.zeros(21))
    cands.note(6.9, RESTORE_VIOLATION, np.full(21, near))  # the same vault, lower
    assert [h for h, _ in cands.entries] == [7.0]
    cands.note(7.1, 0.01, np.full(21, near))  # the same, higher: replaces it
    assert [h for h, _ in cands.entries] == [7.1]
    np.testing.assert_array_equal(cands.entries[0][1], np.full(21, near))
    n = 2 * polish.CANDIDATES
    for k in range(n):  # distinct points, rising, all below 7.1
        cands.note(5.0 + 0.05 * k, 0.0, np.full(21, 0.1 * (k + 1)))
    heights = [h for h, _ in cands.entries]
    assert len(heights) == polish.CANDIDATES and heights == sorted(heights, reverse=True)
    assert heights[0] == 7.1  # and the highest of the rest
    assert heights[-1] == pytest.approx(5.0 + 0.05 * (n - polish.CANDIDATES + 1))


def test_polish_starts_from_the_best_feasible_vault_then_distinct_candidates():
    best = np.zeros(21)
    cands = polish.Candidates()
    for h, x in [(7.5, best + 1e-3), (7.4, best + 0.1), (7.3, best + 0.1 + 1e-3),
                 (7.2, best + 0.2), (7.1, best + 0.3)]:
        cands.entries.append((h, x))
    starts = polish.choose_starts(best, cands, 3)
    assert len(starts) == 3
    for got, want in zip(starts, (best, best + 0.1, best + 0.2)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(polish.choose_starts(best, None, 3), [best])


def test_the_choice_is_the_highest_vault_whose_height_is_converged_at_its_step():
    xa, xb, xc = (np.full(21, v) for v in (0.1, 0.2, 0.3))
    converged = {}

    def height_change(x):  # only the height criterion decides
        return 0.5e-3 if converged[round(float(x[0]), 6)] else 2e-3

    found = [(7.0, xc, 0.0), (8.0, xa, 0.0), (7.5, xb, 1e-4)]
    converged.update({0.1: False, 0.2: True, 0.3: True})
    (h, x, violation), passed_over = polish.converged_best(found, height_change)
    assert (h, violation, passed_over) == (7.5, 1e-4, 1) and x is xb
    converged.update({0.1: False, 0.2: False, 0.3: False})  # none passes: the highest
    (h, x, _), passed_over = polish.converged_best(found, height_change)
    assert (h, passed_over) == (8.0, 0) and x is xa


def test_a_polish_start_outside_the_constraints_is_brought_inside_first(easy_job_file):
    # The public polish of one start, as the optimiser's workers run it: no torques at
    # all (the pole straightens at once) miss a bound; the polish projects the start
    # inside and reports a feasible vault, which the problem confirms.
    job = load_job(easy_job_file)
    x0 = np.zeros(21)
    first = problem.evaluate(job.scenario, problem.to_controls(job, x0), job.bounds)
    assert not first.feasible
    result = polish.polish_start(job, x0, polish.path_samples(job.scenario, first))
    assert result.x is not None and result.max_violation <= FEASIBILITY_TOL
    again = problem.evaluate(job.scenario, problem.to_controls(job, result.x), job.bounds)
    assert again.feasible and again.height_m == result.height_m
    assert again.max_violation == result.max_violation
    assert result.evaluations > 1 + 21 and result.slsqp_runs >= 1


# --- in-process runs ---------------------------------------------------------------------

@pytest.mark.parametrize("easy", [False, True], ids=["benchmark_bounds", "easy_bounds"])
def test_tiny_optimisation_is_the_same_whatever_the_number_of_workers(easy, easy_job_file):
    if easy:
        job = load_job(easy_job_file)
    else:
        job = load_job(BENCHMARK_TOML).replace_settings(
            starts=1, seed_evaluations=64, screen_evaluations=32, evaluations=64, popsize=8,
            slsqp_iterations=1)
    results = [optimize(job.replace_settings(workers=w)) for w in (1, 2)]
    one, two = results
    for res in results:
        assert all(hasattr(res, f) for f in RESULT_FIELDS)
        assert isinstance(res.torques, Poly6Torques)
        assert res.seed == 1 and res.wall_s > 0.0
        # With the benchmark's bounds these budgets end infeasible, reporting the least
        # penalised vault, which can be one that straightens the pole at once (1.8 m).
        assert math.isfinite(res.height_m) and res.height_m > (2.0 if easy else 1.5)
        assert res.vault.stop_reason in ("released", "fell_back")  # the pole straight again
        assert res.feasible == (res.max_violation <= 1e-3)
        assert res.history_columns == HISTORY_COLUMNS
        assert tuple(f.name for f in dataclasses.fields(res.history[0])) == HISTORY_COLUMNS
        evals = [row.evaluations for row in res.history]
        assert evals == sorted(evals) and evals[-1] == res.evaluations
        # The polish runs with or without a feasible CMA-ES vault.
        assert {row.phase for row in res.history} >= {"seed", "screen", "cmaes", "slsqp"}
        # The result carries its vault and step check: those of its torques.
        assert res.vault.height_m == res.height_m
        assert res.step_check == problem.check_step(job.scenario, res.torques)
        assert 1 <= len(res.polish_starts) <= job.settings.polish_starts
        if not res.feasible:  # nothing was brought inside: the result is the first start
            assert res.torques == problem.node_basis(job).to_torques(res.polish_starts[0])
    if easy:  # a feasible vault was found, so SLSQP polished it and the choice followed
        assert one.feasible and [r.phase for r in one.history[-3:]] == ["slsqp", "slsqp", "select"]
        assert one.height_m == one.history[-1].height_m
        assert one.history[-1].best_height_m >= one.height_m
    assert comparable(one) == comparable(two)


@pytest.mark.parametrize("bar_x_min_m, screen, restarted", [(5.0, 96, True), (-2.0, 480, False)])
def test_a_screen_without_a_feasible_vault_is_searched_again_relaxed(
        bar_x_min_m, screen, restarted, easy_job_file):
    # A bar window 5-9 m past the box admits no vault, and every vault misses it by
    # more than its width: the screen has lost, so the open-loop search starts again
    # from the seed (a new CMA-ES run: generation 1, sigma0 / 3) with the seed's summed
    # violation as its first allowance, shrinking from there. It ends with no feasible
    # vault, so the `restarts` further seeds are tried; their screens lose too, and
    # the polish starts from the first run. With the easy window the screen finds a
    # feasible vault, its run goes on unrelaxed, and no further seed is tried.
    job = load_job(easy_job_file).replace_settings(starts=1, restarts=2,
                                                   screen_evaluations=screen, evaluations=48)
    job = dataclasses.replace(job, bounds=dataclasses.replace(
        job.bounds, bar_x_min_m=bar_x_min_m, bar_x_max_m=bar_x_min_m + 4.0))
    res = optimize(job)
    screen_rows = [r for r in res.history if r.phase == "screen"]
    cmaes_rows = [r for r in res.history if r.phase == "cmaes"]
    first = cmaes_rows[0]
    assert screen_rows and all(r.allowance == 0.0 for r in screen_rows)
    seeds_screened = sorted({r.start for r in screen_rows})
    assert seeds_screened == ([1, 2, 3] if restarted else [1])
    assert {r.start for r in cmaes_rows} == {1}  # the first seed's run goes on
    if restarted:
        assert not res.feasible and all(math.isnan(r.best_height_m) for r in screen_rows)
        assert first.generation == 1
        assert first.sigma == pytest.approx(job.settings.sigma0 / 3.0, rel=0.3)
        allowances = [r.allowance for r in cmaes_rows]
        assert allowances[0] > 1.0  # at least the bar window's miss
        # Shrinking to zero once the run has used screen + evaluations / 2 (120 here).
        positive = [a for a in allowances if a > 0.0]
        assert np.all(np.diff(positive) < 0.0) and allowances[-1] == 0.0
        # Still no feasible vault at the end of its budget (screen + evaluations): the
        # run goes on for `evaluations` more, once, then the polish tries.
        run_evaluations = len(cmaes_rows) * job.settings.popsize
        assert run_evaluations == screen + 2 * job.settings.evaluations
        assert res.history[-1].phase == "slsqp"
        # No further seed kept its vault: the result is exactly that without them.
        alone = optimize(job.replace_settings(restarts=0))
        assert res.height_m == alone.height_m
        assert res.torques == alone.torques
        assert ([r.best_penalised_m for r in cmaes_rows]
                == [r.best_penalised_m for r in alone.history if r.phase == "cmaes"])
    else:
        assert math.isfinite(screen_rows[-1].best_height_m)
        assert first.generation == screen_rows[-1].generation + 1
        assert all(r.allowance == 0.0 for r in cmaes_rows)


def test_a_failed_search_from_a_given_initial_guess_is_not_restarted_from_new_seeds(
        easy_job_file):
    # The robustness test starts from its guess alone: a search from it that finds no
    # feasible vault is polished as it is, never replaced by a feedback-tracker seed.
    job = load_job(easy_job_file).replace_settings(starts=1, restarts=2, screen_evaluations=96,
                                                   evaluations=48, slsqp_iterations=0)
    job = dataclasses.replace(job, bounds=dataclasses.replace(job.bounds, bar_x_min_m=5.0,
                                                              bar_x_max_m=9.0))
    res = optimize(job, initial_torques=Poly6Torques())
    assert {r.phase for r in res.history} == {"screen", "cmaes"}
    assert {r.start for r in res.history if r.phase == "screen"} == {1}
    assert next(r for r in res.history if r.phase == "cmaes").allowance > 0.0


# --- SIGKILL and resume ---------------------------------------------------------------

def _load_checkpoint(path):
    with open(path, "rb") as fh:
        return pickle.load(fh)["state"]


def run_until_killed(job_file, out_dir, kill_when, *extra, delay_s=0.0, timeout_s=120):
    """Start `mjvault optimize`, SIGKILL it `delay_s` after its checkpoint satisfies `kill_when`.

    Returns the checkpointed state that triggered the kill.
    """
    ckpt = out_dir / CHECKPOINT_FILE
    proc = subprocess.Popen(
        [sys.executable, "-m", "mjvault", "optimize", str(job_file), "--out", str(out_dir),
         "--quiet", *extra],
        env=subprocess_env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, start_new_session=True)
    seen, trigger = None, None
    deadline = time.monotonic() + timeout_s
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            with contextlib.suppress(FileNotFoundError):
                mtime = os.stat(ckpt).st_mtime_ns
                if mtime != seen:
                    seen = mtime
                    state = _load_checkpoint(ckpt)
                    if kill_when(state):
                        time.sleep(delay_s)
                        os.kill(proc.pid, signal.SIGKILL)
                        trigger = state
                        break
            time.sleep(0.002)
        proc.wait(timeout=30)
    finally:
        # Worker processes of the killed run, if any outlived it.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stderr = proc.stderr.read().decode()
        proc.stderr.close()
    assert trigger is not None, f"the run ended ({proc.returncode}) before the kill: {stderr}"
    assert proc.returncode == -signal.SIGKILL
    assert not (out_dir / "result.json").exists()
    return trigger


def generations(state, phase, start=None) -> int:
    """Checkpointed generations of `phase` (of one start, 1-based, when given)."""
    return sum(row.phase == phase and (start is None or row.start == start)
               for row in state.history)


def assert_same_run(a: Path, b: Path):
    ra = json.loads((a / "result.json").read_text(encoding="utf-8"))
    rb = json.loads((b / "result.json").read_text(encoding="utf-8"))
    for key in ("height_m", "torques", "evaluations", "constraints", "feasible",
                "release_time_s", "apex_x_m", "energy"):
        assert ra[key] == rb[key], key
    same_ignoring_wall_time(ra, rb)
    assert (a / "torques.json").read_bytes() == (b / "torques.json").read_bytes()
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    assert history_without_wall_time(a) == history_without_wall_time(b)


def test_sigkill_and_resume_give_the_uninterrupted_result(easy_job_file, reference_run, tmp_path):
    out = tmp_path / "killed"
    # Killed in the feedback-seed phase of the first start; resumed with another number
    # of workers (the checkpoint does not depend on it) and killed in the second start,
    # after one screen has finished; resumed and killed in the continued CMA-ES phase.
    first = run_until_killed(easy_job_file, out, lambda s: len(s.history) >= 3)
    assert generations(first, "seed", 1) == len(first.history)
    second = run_until_killed(easy_job_file, out, lambda s: generations(s, "seed", 2) >= 3,
                              "--resume", "--workers", "1")
    assert generations(second, "screen", 1) > 0 and generations(second, "cmaes") == 0
    third = run_until_killed(easy_job_file, out, lambda s: generations(s, "cmaes") >= 3,
                             "--resume")
    assert generations(third, "slsqp") == 0
    proc = cli("optimize", easy_job_file, "--out", out, "--quiet", "--resume", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert_same_run(out, reference_run)
    reference = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    assert reference["feasible"]  # the run got through SLSQP
    assert history_without_wall_time(reference_run)[-1]["phase"] == "select"


def test_sigkill_during_a_further_seed_resumes_to_the_uninterrupted_result(tmp_path):
    # A bar window no vault reaches: the search ends without a feasible vault and tries
    # its further seeds. Killed in the second one's tracker phase, then resumed.
    job_file = tmp_path / "no_vault.toml"
    job_file.write_text(EASY_JOB.replace("\nstarts = 2", "\nstarts = 1\nrestarts = 2")
                        .replace("evaluations = 240", "evaluations = 48")
                        .replace("bar_x_min_m = -2.0", "bar_x_min_m = 5.0")
                        .replace("bar_x_max_m = 2.0", "bar_x_max_m = 9.0"), encoding="utf-8")
    whole = tmp_path / "whole"
    proc = cli("optimize", job_file, "--out", whole, "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert {r["start"] for r in history_without_wall_time(whole) if r["phase"] == "seed"} \
        == {"1", "2", "3"}
    out = tmp_path / "killed"
    state = run_until_killed(job_file, out, lambda s: generations(s, "seed", 3) >= 2)
    assert state.failed is not None and generations(state, "screen", 2) > 0
    proc = cli("optimize", job_file, "--out", out, "--quiet", "--resume", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert_same_run(out, whole)


def test_history_csv_gives_each_column_one_meaning(reference_run):
    text = (reference_run / "history.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == ",".join(HISTORY_COLUMNS)
    rows = list(csv.DictReader(text_io.StringIO(text)))
    only = {  # the columns that only some phases fill
        "cmaes": {"start", "generation", "best_penalised_m", "sigma", "allowance"},
        "slsqp": {"polish_start", "slsqp_runs", "restored"},
        "select": {"passed_over"}}
    for row in rows:
        kind = "cmaes" if row["phase"] in CMAES_PHASES else row["phase"]
        for phase, columns in only.items():
            for column in columns:
                assert (row[column] != "") == (phase == kind), (row, column)
    cmaes = [r for r in rows if r["phase"] in CMAES_PHASES]
    assert {int(r["start"]) for r in cmaes} == {1, 2}  # the two starts, 1-based
    assert [int(r["generation"]) for r in cmaes][:2] == [1, 2]
    polished = [r for r in rows if r["phase"] == "slsqp"]
    assert [int(r["polish_start"]) for r in polished] == [1, 2]
    # The highest feasible vault so far never falls, through the polish and the choice.
    best = [float(r["best_height_m"]) for r in rows]
    known = [b for b in best if not math.isnan(b)]
    assert known == sorted(known) and best[-1] >= float(rows[-1]["height_m"])
    result = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    assert float(rows[-1]["height_m"]) == result["height_m"]


def test_resuming_a_finished_run_rewrites_the_same_result(easy_job_file, reference_run, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(reference_run, out)
    proc = cli("optimize", easy_job_file, "--out", out, "--quiet", "--resume", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert_same_run(out, reference_run)


# --- checkpoints that cannot be resumed -------------------------------------------------

def assert_one_line_error(proc, *fragments):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("mjvault: --resume: ")
    for fragment in fragments:
        assert fragment in lines[0]
    assert proc.stdout == ""


def test_garbage_checkpoint_is_a_usage_error(easy_job_file, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / CHECKPOINT_FILE).write_bytes(b"\x00\x17 not a pickle \xff" * 40)
    proc = cli("optimize", easy_job_file, "--out", out, "--quiet", "--resume", cwd=tmp_path)
    assert_one_line_error(proc, str(out / CHECKPOINT_FILE), "corrupt checkpoint")
    assert sorted(p.name for p in out.iterdir()) == [CHECKPOINT_FILE]  # nothing written


def test_checkpoint_of_another_seed_is_a_usage_error(easy_job_file, reference_run, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    shutil.copy(reference_run / CHECKPOINT_FILE, out / CHECKPOINT_FILE)
    proc = cli("optimize", easy_job_file, "--out", out, "--quiet", "--resume", "--seed", "2",
               cwd=tmp_path)
    assert_one_line_error(proc, "different job or seed")
    assert sorted(p.name for p in out.iterdir()) == [CHECKPOINT_FILE]


@pytest.mark.parametrize("content, message", [
    (b"", "corrupt checkpoint"),
    (pickle.dumps({"version": 99, "state": None}), "not an mjvault checkpoint of version"),
    (pickle.dumps(["a list"]), "not an mjvault checkpoint of version"),
    # An older version's checkpoint names a class that has moved since.
    (b"cmjvault.optimize.adapters\nCMAES\n.", "not an mjvault checkpoint of version"),
], ids=["empty", "other_version", "other_object", "moved_class"])
def test_unusable_checkpoint_raises_checkpoint_error(easy_job_file, tmp_path, content, message):
    (tmp_path / CHECKPOINT_FILE).write_bytes(content)
    with pytest.raises(CheckpointError, match=message):
        optimize(load_job(easy_job_file), out_dir=tmp_path, resume=True)


def test_truncated_checkpoint_is_corrupt(easy_job_file, reference_run, tmp_path):
    blob = (reference_run / CHECKPOINT_FILE).read_bytes()
    (tmp_path / CHECKPOINT_FILE).write_bytes(blob[: len(blob) // 2])
    with pytest.raises(CheckpointError, match="corrupt checkpoint"):
        optimize(load_job(easy_job_file), out_dir=tmp_path, resume=True)


def test_checkpoint_of_another_job_is_refused(easy_job_file, reference_run, tmp_path):
    shutil.copy(reference_run / CHECKPOINT_FILE, tmp_path / CHECKPOINT_FILE)
    job = load_job(easy_job_file)
    with pytest.raises(CheckpointError, match="different job or seed"):
        optimize(job.replace_settings(evaluations=104), out_dir=tmp_path, resume=True)
    # The number of workers is not part of the job's identity.
    assert job.replace_settings(workers=1).digest() == job.digest()


def test_resume_without_checkpoint_is_a_usage_error(easy_job_file, tmp_path):
    proc = cli("optimize", easy_job_file, "--out", tmp_path / "empty", "--quiet", "--resume",
               cwd=tmp_path)
    assert_one_line_error(proc, "no checkpoint to resume")


# --- the optimum reproduces ---------------------------------------------------------

def test_simulate_reproduces_the_optimum(easy_job_file, reference_run, tmp_path):
    proc = cli("simulate", easy_job_file, "--torques", reference_run / "torques.json",
               "--out", tmp_path / "sim", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    sim = json.loads((tmp_path / "sim" / "result.json").read_text(encoding="utf-8"))
    opt = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    assert abs(sim["height_m"] - opt["height_m"]) <= REPRODUCED_HEIGHT_ATOL_M
    assert sim["stop_reason"] == opt["stop_reason"]
    assert opt["stop_reason"] in ("released", "fell_back")  # the tiny budget's vault
    assert sim["release_time_s"] == opt["release_time_s"]
    assert sim["torques"] == opt["torques"]


def test_a_warm_start_skips_the_tracker_and_is_recorded(easy_job_file, reference_run, tmp_path):
    # --start: the open-loop search begins at the given torques (e.g. a neighbouring
    # sweep point's optimum); result.json keeps them so that the run can be repeated.
    start = reference_run / "torques.json"
    proc = cli("optimize", easy_job_file, "--out", tmp_path / "warm", "--quiet",
               "--start", start, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    warm = json.loads((tmp_path / "warm" / "result.json").read_text(encoding="utf-8"))
    assert warm["start_torques"] == json.loads(start.read_text(encoding="utf-8"))
    assert warm["feasible"]
    phases = {row["phase"] for row in csv.DictReader(
        text_io.StringIO((tmp_path / "warm" / "history.csv").read_text(encoding="utf-8")))}
    assert "seed" not in phases and "screen" in phases
    cold = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    assert cold["start_torques"] is None


def test_a_missing_warm_start_is_a_usage_error_before_anything_is_written(easy_job_file, tmp_path):
    proc = cli("optimize", easy_job_file, "--out", tmp_path / "out", "--start",
               tmp_path / "nope.json", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr == f"mjvault: --start: {tmp_path / 'nope.json'}: no such file\n"
    assert not (tmp_path / "out").exists()


def test_optimum_carries_its_step_check(reference_run):
    opt = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    check = opt["step_check"]
    assert set(check) == {"timestep_s", "height_m", "height_change_m", "residual_fraction",
                          "fine_residual_fraction", "converged"}
    assert check["timestep_s"] == opt["scenario"]["timestep_s"] / 4
    assert check["height_change_m"] == pytest.approx(check["height_m"] - opt["height_m"],
                                                      abs=1e-12)
    assert check["converged"] == (abs(check["height_change_m"]) < 1e-3
                                  and check["residual_fraction"] <= 1e-3)


# --- job files ---------------------------------------------------------------------------

def test_power_unbounded_job_is_the_benchmark_without_power_bounds():
    bench = load_job(BENCHMARK_TOML)
    unbounded = load_job(REPO / "optimize" / "power_unbounded.toml")
    assert unbounded.scenario == bench.scenario
    assert unbounded.settings == bench.settings
    assert unbounded.bounds == dataclasses.replace(bench.bounds, shoulder_power_W=None,
                                                   hip_power_W=None)


def test_the_benchmark_job_is_the_single_shooting_one_solved_by_the_exact_direct_method():
    bench = load_job(EXACT_TOML)
    single = load_job(BENCHMARK_TOML)
    assert bench.scenario == single.scenario and bench.bounds == single.bounds
    assert single.settings.method == "single_shooting"
    assert bench.settings == dataclasses.replace(
        single.settings, starts=2, method="direct", direct_derivatives="exact",
        direct_from="search", direct_starts=2, direct_relax_hand_Nm=200.0, direct_iterations=3000,
        pull=True)
    free = load_job(REPO / "optimize" / "benchmark_free.toml")
    assert free.scenario == bench.scenario and free.bounds == bench.bounds
    assert free.settings == dataclasses.replace(bench.settings, controls="free", pull=False)
    no_pull = load_job(REPO / "optimize" / "benchmark_no_pull.toml")
    assert no_pull.scenario == bench.scenario and no_pull.bounds == bench.bounds
    assert no_pull.settings == dataclasses.replace(bench.settings, pull=False)


def test_hand_power_bounded_job_is_the_benchmark_with_a_hand_power_bound():
    bench = load_job(BENCHMARK_TOML)
    bounded = load_job(REPO / "optimize" / "hand_power_bounded.toml")
    assert bench.bounds.hand_power_W is None
    assert bounded.scenario == bench.scenario and bounded.settings == bench.settings
    assert bounded.bounds == dataclasses.replace(bench.bounds, hand_power_W=2000.0)


def test_long_job_is_the_benchmark_with_a_larger_budget():
    bench = load_job(BENCHMARK_TOML)
    long = load_job(REPO / "optimize" / "benchmark_long.toml")
    assert long.scenario == bench.scenario and long.bounds == bench.bounds
    assert long.settings == dataclasses.replace(bench.settings, evaluations=60000)
    assert long.settings.evaluations > 6 * bench.settings.evaluations


def test_polish16_job_is_the_benchmark_with_sixteen_polish_starts():
    bench = load_job(BENCHMARK_TOML)
    polish16 = load_job(REPO / "optimize" / "benchmark_polish16.toml")
    assert polish16.scenario == bench.scenario and polish16.bounds == bench.bounds
    assert polish16.settings == dataclasses.replace(bench.settings, polish_starts=16)
    # The CMA-ES run keeps this many candidate starts besides its best feasible vault.
    assert polish16.settings.polish_starts <= 1 + polish.CANDIDATES


@pytest.mark.parametrize("section, line, expected", [
    ("bounds", "takeoff_energy_excess_J = 0.0", 0.0),
    ("bounds", "takeoff_energy_excess_J = 5", 5),
    ("bounds", "takeoff_energy_excess_J = false", None),
    ("bounds", "takeoff_energy_excess_J = -1.0",
     "bounds.takeoff_energy_excess_J: must be zero or more"),
    ("bounds", "shoulder_torque_Nm = false", "bounds.shoulder_torque_Nm: a torque-actuated vaulter needs"),
    ("bounds", "hand_torque_Nm = false", "bounds.hand_torque_Nm: only the power, take-off energy"),
    ("optimizer", "restarts = 0", 0),
    ("optimizer", "restarts = 3", 3),
    ("optimizer", "restarts = -1", "optimizer.restarts: must be ≥ 0, got -1"),
    ("optimizer", "restarts = 1.5", "optimizer.restarts: must be an integer, got 1.5"),
    ("optimizer", 'direct_solver = "ipopt"', "ipopt"),
    ("optimizer", 'direct_solver = "newton"',
     "optimizer.direct_solver: must be one of slsqp, ipopt, got 'newton'"),
])
def test_a_line_of_a_job_file_is_read_or_refused_by_name(tmp_path, section, line, expected):
    path = tmp_path / "job.toml"
    path.write_text(f'[scenario]\nbase = "benchmark"\n\n[{section}]\n{line}\n', encoding="utf-8")
    if isinstance(expected, str) and ": " in expected:  # a refusal, by field name
        with pytest.raises(ConfigError, match=expected):
            load_job(path)
        return
    job = load_job(path)
    name = line.split(" =")[0]
    got = getattr(job.bounds if section == "bounds" else job.settings, name)
    assert got == expected


def test_the_benchmark_job_has_no_takeoff_energy_bound_and_two_further_seeds():
    job = load_job(BENCHMARK_TOML)
    assert job.bounds.takeoff_energy_excess_J is None  # as in the thesis
    assert job.settings.restarts == 2


# --- the benchmark job itself -----------------------------------------------------------------

@pytest.mark.slow
def test_benchmark_killed_in_cmaes_and_in_slsqp_resumes_to_the_same_result(tmp_path):
    """The full benchmark budget: ~3 uninterrupted-run times (≈ 2 min on 2 cores)."""
    ref = tmp_path / "reference"
    proc = cli("optimize", BENCHMARK_TOML, "--out", ref, "--quiet", cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "killed"
    run_until_killed(BENCHMARK_TOML, out, lambda s: generations(s, "cmaes") >= 50,
                     timeout_s=600)
    state = run_until_killed(BENCHMARK_TOML, out, lambda s: s.phase == "slsqp", "--resume",
                             delay_s=1.0, timeout_s=600)
    assert generations(state, "slsqp") == 0  # killed while polishing
    proc = cli("optimize", BENCHMARK_TOML, "--out", out, "--quiet", "--resume", cwd=tmp_path,
               timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert_same_run(out, ref)
    assert json.loads((ref / "result.json").read_text(encoding="utf-8"))["feasible"]


@pytest.mark.slow
def test_benchmark_killed_in_its_exact_direct_phase_resumes_to_the_same_result(tmp_path):
    """The default benchmark job (exact direct method, ~1–2 min a run on 2 cores),
    SIGKILLed 10 s into its direct phase and resumed: the direct phase runs again from
    its checkpointed start and ends where the uninterrupted run ended."""
    ref = tmp_path / "reference"
    proc = cli("optimize", EXACT_TOML, "--out", ref, "--quiet", cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "killed"
    state = run_until_killed(EXACT_TOML, out, lambda s: s.phase == "direct", delay_s=10.0,
                             timeout_s=900)
    assert state.phase == "direct" and not state.direct
    proc = cli("optimize", EXACT_TOML, "--out", out, "--quiet", "--resume", cwd=tmp_path,
               timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert_same_run(out, ref)
    record = json.loads((ref / "result.json").read_text(encoding="utf-8"))
    assert record["feasible"] and record["direct"][0]["converged"]


# --- the direct method -------------------------------------------------------------------

DIRECT_JOB = EASY_JOB.replace("sigma0 = 0.05", "sigma0 = 0.05\nmethod = \"direct\"\n"
                              "direct_starts = 1\ndirect_iterations = 40")


@pytest.mark.slow
def test_the_direct_method_follows_the_polish_and_resumes_after_sigkill(reference_run, tmp_path):
    """method = "direct": the polish's best result starts a direct solve whose answer,
    simulated again by single shooting, is the result where it is feasible and higher.
    Killed in the direct phase and resumed, the run ends as the uninterrupted one."""
    job_file = tmp_path / "direct.toml"
    job_file.write_text(DIRECT_JOB, encoding="utf-8")
    whole = tmp_path / "whole"
    proc = cli("optimize", job_file, "--out", whole, "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((whole / "result.json").read_text(encoding="utf-8"))
    single = json.loads((reference_run / "result.json").read_text(encoding="utf-8"))
    (solve,) = result["direct"]
    # (40 iterations end feasible on some CPUs and not on others: both are checked below.)
    assert solve["iterations"] >= 1
    # Where its time went: one stage (nothing relaxed), its rounds, the answer's round.
    (stage,) = solve["stages"]
    assert stage["name"] == "solve" and stage["height_m"] == solve["height_m"]
    assert stage["rounds"][stage["kept"]]["height_m"] == solve["height_m"]
    assert stage["wall_s"] <= solve["wall_s"]
    # One solve: one level if it converged, none if not; no estimate from one solve.
    counted = solve["converged"] and solve["feasible"]
    assert result["levels"]["solves"] == 1
    assert result["levels"]["converged"] == int(counted)
    assert result["levels"]["expected_optima"] is None and not result["levels"]["stop"]
    assert result["feasible"]
    # The direct answer is taken only where single shooting confirms it, so the result
    # is never below the single-shooting one of the same job and seed.
    assert result["height_m"] >= single["height_m"]
    rows = history_without_wall_time(whole)
    assert [r["phase"] for r in rows[-2:]] == ["direct", "select"]
    if not solve["feasible"]:
        # An answer single shooting finds infeasible is never the result.
        assert result["height_m"] == pytest.approx(single["height_m"], abs=1e-9)
    elif int(rows[-1]["passed_over"] or 0) == 0:
        # (The answer's node coordinates map back to torques to the last bits.)
        assert result["height_m"] == pytest.approx(max(single["height_m"], solve["height_m"]),
                                                   abs=1e-9)
    else:
        # A higher answer not converged at the step is passed over, as in the polish.
        assert solve["height_m"] > result["height_m"] == pytest.approx(single["height_m"],
                                                                       abs=1e-9)
    out = tmp_path / "killed"
    run_until_killed(job_file, out, lambda s: s.phase == "direct")
    proc = cli("optimize", job_file, "--out", out, "--quiet", "--resume", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert_same_run(out, whole)


def _blas_threads(info):
    return {lib["internal_api"]: lib["num_threads"] for lib in info if lib["user_api"] == "blas"}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: BLAS has one thread anyway")
def test_the_search_and_its_workers_run_blas_on_one_thread(tmp_path):
    """The optimum depends on the order the linear algebra sums in, which a
    multithreaded BLAS ties to the machine's cores: the search pins it to one thread,
    in its own process and in its workers, and gives the caller's setting back."""
    import threadpoolctl

    from mjvault.optimize.workers import Workers

    before = _blas_threads(threadpoolctl.threadpool_info())
    assert before and max(before.values()) > 1  # else this test could not fail
    seen = []
    path = tmp_path / "easy.toml"
    path.write_text(EASY_JOB, encoding="utf-8")
    job = load_job(path).replace_settings(seed_evaluations=16, screen_evaluations=8,
                                          evaluations=0, starts=1)
    optimize(job.replace_settings(slsqp_iterations=0),
             progress=lambda status: seen.append(_blas_threads(threadpoolctl.threadpool_info())))
    assert seen and all(set(s.values()) == {1} for s in seen)
    assert _blas_threads(threadpoolctl.threadpool_info()) == before
    workers = Workers(job)
    try:
        assert set(_blas_threads(workers.pool.apply(threadpoolctl.threadpool_info)).values()) == {1}
    finally:
        workers.close()


def test_ipopt_without_casadi_is_refused_by_name(tmp_path, monkeypatch):
    """direct_solver = "ipopt" needs the optional casadi; without it the job file is
    refused at loading, naming the field, not deep inside a solve."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "casadi" else real(name, *a))
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\ndirect_solver = "ipopt"\n',
                    encoding="utf-8")
    with pytest.raises(ConfigError, match=r'job.toml: optimizer.direct_solver: "ipopt" needs casadi'):
        load_job(path)
    monkeypatch.undo()
    assert load_job(path).settings.direct_solver == "ipopt"


def test_direct_from_search_starts_from_the_polish_starts_and_skips_the_polish(
        easy_job_file, monkeypatch):
    """direct_from = "search": the direct solves start from the starts the polish would
    have had (the search's best feasible vault first, then its distinct candidates),
    `direct_starts` of them, and no polish runs; the default starts from the polish."""
    from mjvault.optimize import direct
    from mjvault.optimize.workers import Workers

    seen = []

    def fake_direct(self, starts, *, on_iterations=None, interval_s=2.0):
        seen.append([np.array(x) for x in starts])
        return [direct.Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                               "not solved here", 0, 0.0) for _ in starts]

    monkeypatch.setattr(Workers, "direct", fake_direct)
    monkeypatch.setattr(Workers, "polish", lambda *a, **k: pytest.fail("the polish ran"))
    job = load_job(easy_job_file).replace_settings(
        starts=1, method="direct", direct_from="search", direct_starts=3, polish_starts=1)
    res = optimize(job)
    (starts,) = seen
    assert len(res.polish_starts) == len(starts) >= 2  # the candidates, not polish_starts
    assert len(starts) <= 3
    for x, y in zip(starts, res.polish_starts):
        np.testing.assert_array_equal(x, y)
    assert res.feasible  # the search's own best vault stays the result
    assert "slsqp" not in {r.phase for r in res.history}


def test_direct_from_is_checked_by_name_and_leaves_polish_digests_alone(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\nmethod = "direct"\n'
                    'direct_from = "cmaes"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"job.toml: optimizer.direct_from: must be one of "
                                          r"polish, search, got 'cmaes'"):
        load_job(path)
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\nmethod = "direct"\n',
                    encoding="utf-8")
    default = load_job(path)
    assert default.settings.direct_from == "polish"
    assert "direct_from" not in default.identity_dict()["optimizer"]
    search = default.replace_settings(direct_from="search")
    assert search.identity_dict()["optimizer"]["direct_from"] == "search"
    assert search.digest() != default.digest()


def test_relaxing_the_hand_narrowing_solves_the_relaxed_job_then_the_job_from_its_answer(
        monkeypatch):
    """direct_relax_hand_Nm: the first solve is of the job with the hand bound narrowing
    to that value at release, the second of the job itself from the first's torques;
    where IPOPT's second answer is infeasible, SLSQP tightens from the same torques and
    the feasible answer is kept; the Outcome counts every solve's iterations and names
    each solve as a stage (where a start's time went). A relaxed
    answer infeasible for the relaxed job is not a start; off, one solve of the job."""
    from mjvault.optimize import direct

    calls = []
    plan = {}  # call number -> (feasible, violation) of its answer; default feasible

    def fake_solve(job, torques, *, solver, **kw):
        calls.append((job.bounds.hand_torque_release_Nm, solver,
                      problem.node_basis(job).from_torques(torques)))
        feasible, violation = plan.get(len(calls), (True, 0.0))
        answer = problem.node_basis(job).to_torques(np.full(21, 0.01 * len(calls)))
        return types.SimpleNamespace(
            torques=answer, vault=types.SimpleNamespace(pole_released=True, height_m=8.0),
            height_m=8.0, feasible=feasible, rounds=(), kept=0,
            evaluation=types.SimpleNamespace(max_violation=violation),
            solution=types.SimpleNamespace(jacobians=7, wall_s=1.5, success=True, message="ok",
                                           point=types.SimpleNamespace(defect=0.0)))

    monkeypatch.setattr(direct, "solve", fake_solve)
    job = Job().replace_settings(method="direct", direct_relax_hand_Nm=200.0,
                                 direct_solver="ipopt")
    release = job.bounds.hand_torque_release_Nm
    x0 = np.full(21, 0.3)
    out = direct.solve_start(job, x0)
    (b1, s1, x1), (b2, s2, x2) = calls
    assert (b1, s1, b2, s2) == (200.0, "ipopt", release, "ipopt")
    np.testing.assert_allclose(x1, x0)
    np.testing.assert_allclose(x2, 0.01)  # the relaxed answer
    np.testing.assert_allclose(out.x, 0.02)  # the second's answer
    assert out.iterations == 14 and out.wall_s == 3.0 and out.feasible
    assert [(st.name, st.solver, st.feasible) for st in out.stages] == [
        ("relaxed", "ipopt", True), ("tightened", "ipopt", True)]

    calls.clear()
    plan.update({2: (False, 0.9)})  # IPOPT's tightened answer infeasible
    out = direct.solve_start(job, x0)
    assert [(b, s) for b, s, _ in calls] == [(200.0, "ipopt"), (release, "ipopt"),
                                             (release, "slsqp")]
    np.testing.assert_allclose(calls[2][2], 0.01)  # SLSQP from the relaxed answer too
    np.testing.assert_allclose(out.x, 0.03)
    assert out.feasible and out.iterations == 21
    assert [(st.name, st.solver, st.feasible) for st in out.stages] == [
        ("relaxed", "ipopt", True), ("tightened", "ipopt", False),
        ("tightened by slsqp", "slsqp", True)]

    calls.clear()
    plan.clear()
    plan.update({1: (False, 0.5)})  # the relaxed answer is not a vault of the relaxed job
    direct.solve_start(job, x0)
    np.testing.assert_allclose(calls[1][2], x0)

    calls.clear()
    plan.clear()
    out = direct.solve_start(job.replace_settings(direct_relax_hand_Nm=0.0), x0)
    assert [(b, s) for b, s, _ in calls] == [(release, "ipopt")]
    assert [st.name for st in out.stages] == ["solve"]


@pytest.mark.parametrize("value, message", [
    ("-1.0", "must be zero (off) or more"),
    ("100.0", "must lie above bounds.hand_torque_release_Nm (100)"),
    ("700.0", ("must lie above bounds.hand_torque_release_Nm (100) and not above "
               "bounds.hand_torque_Nm (600), got 700")),
])
def test_the_relaxed_hand_narrowing_is_checked_by_name(tmp_path, value, message):
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\nmethod = "direct"\n'
                    f'direct_relax_hand_Nm = {value}\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape(f"optimizer.direct_relax_hand_Nm: {message}")):
        load_job(path)


def test_the_relaxed_hand_narrowing_leaves_direct_digests_alone():
    default = Job().replace_settings(method="direct")
    assert "direct_relax_hand_Nm" not in default.identity_dict()["optimizer"]
    relaxed = default.replace_settings(direct_relax_hand_Nm=200.0)
    assert relaxed.identity_dict()["optimizer"]["direct_relax_hand_Nm"] == 200.0
    assert relaxed.digest() != default.digest()


def test_the_progress_plan_holds_the_direct_solves_iteration_budget(easy_job_file, monkeypatch):
    """With the direct method the plan counts every solve's iteration budget (as
    DIRECT_ITERATION_VAULTS vaults an iteration) and the direct phase's progress moves
    with the solver's iterations, so its ETA is not zero while the solves run."""
    from mjvault.optimize import direct, search
    from mjvault.optimize.workers import Workers

    def fake_direct(self, starts, *, on_iterations=None, interval_s=2.0):
        for done in (10, 30):
            on_iterations(done)
        return [direct.Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                               "not solved here", 0, 0.0) for _ in starts]

    monkeypatch.setattr(Workers, "direct", fake_direct)
    job = load_job(easy_job_file).replace_settings(
        starts=1, method="direct", direct_from="search", direct_starts=2, direct_iterations=40)
    seen = []
    res = optimize(job, progress=seen.append)
    budget = 2 * 40 * search.DIRECT_ITERATION_VAULTS
    s = job.settings  # the polish skipped: the search's budget and the solves'
    assert search.planned_evaluations(job) == (
        s.starts * (s.seed_evaluations + s.screen_evaluations) + s.evaluations + budget)
    before = [s for s in seen if s.phase != "direct"]
    during = [s for s in seen if s.phase == "direct"]
    assert before and all(s.planned >= s.evaluations + budget for s in before)
    assert [s.evaluations for s in during][:2] == [
        before[-1].evaluations + 10 * search.DIRECT_ITERATION_VAULTS,
        before[-1].evaluations + 30 * search.DIRECT_ITERATION_VAULTS]
    assert all(status.evaluations <= status.planned for status in seen)
    assert res.evaluations >= before[-1].evaluations  # history and result count vaults only


def test_an_infeasible_result_is_the_least_violating_of_the_search_and_direct_answers(
        monkeypatch):
    """Where no vault is feasible, the result is the candidate that misses the constraints
    least by single shooting: a direct answer just outside (a stored search start, 6.31 m,
    0.048 outside) rather than the tiny search's least penalised vault, and the search's
    vault where the direct answer misses more."""
    from mjvault.optimize import direct
    from mjvault.optimize.workers import Workers

    stored = REPO / "docs" / "notes" / "data" / "exact-starts.json"
    near = np.array(json.loads(stored.read_text(encoding="utf-8"))["seed52-1"])
    answers = []

    def fake_direct(self, starts, *, on_iterations=None, interval_s=2.0):
        return [direct.Outcome(x, 6.0, 6.0, False, 0.05, 0.0, False, "not solved here", 1,
                               0.0) for x in answers]

    monkeypatch.setattr(Workers, "direct", fake_direct)
    job = load_job(BENCHMARK_TOML).replace_settings(
        starts=1, seed_evaluations=64, screen_evaluations=32, evaluations=64, popsize=8,
        method="direct", direct_from="search", direct_starts=1, workers=1)
    basis = problem.node_basis(job)

    def violation(x):
        torques = basis.to_torques(x)
        return problem.score(job.scenario, problem.vault(job.scenario, torques),
                             job.bounds).max_violation

    answers[:] = [near]
    res = optimize(job)
    assert not res.feasible
    assert res.max_violation == pytest.approx(violation(near), rel=1e-12)
    np.testing.assert_allclose(basis.from_torques(res.torques), near, atol=1e-9)
    far = np.clip(near * 1.5, -1.0, 1.0)  # a direct answer further outside
    assert violation(far) > res.max_violation
    answers[:] = [far]
    alone = optimize(job)
    assert not alone.feasible and alone.max_violation < violation(far)
    assert alone.max_violation > res.max_violation


def test_the_free_phase_progress_goes_on_from_where_the_direct_phase_ended(easy_job_file,
                                                                          monkeypatch):
    """The direct phase's progress counts solver iterations as vaults, the state one vault
    a solve: the free phase starts its count from the first, never going back."""
    from mjvault.optimize import direct, exact, search
    from mjvault.optimize.workers import Workers

    def fake_direct(self, starts, *, on_iterations=None, interval_s=2.0):
        on_iterations(700)  # over the plan (EXACT_PLAN_ITERATIONS a start)
        return [direct.Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                               "not solved here", 695, 0.0, stages=(None,) * 5)]

    def fake_free(job, torques, *, step_s, on_iteration, threads):
        for _ in range(10):
            on_iteration(1)
        return direct.Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                              "not solved here", 10, 0.0), None

    monkeypatch.setattr(Workers, "direct", fake_direct)
    monkeypatch.setattr(exact, "solve_free", fake_free)
    job = load_job(easy_job_file).replace_settings(
        starts=1, method="direct", direct_from="search", direct_starts=1,
        direct_derivatives="exact", controls="free")
    seen = []
    optimize(job, progress=seen.append)
    phases = [s.phase for s in seen]
    assert "direct" in phases and "free" in phases
    direct_end = max(s.evaluations for s in seen if s.phase == "direct")
    free = [s for s in seen if s.phase == "free"]
    assert direct_end >= 700 * search.EXACT_ITERATION_VAULTS
    assert all(s.evaluations >= direct_end for s in free)
    counts = [s.evaluations for s in seen]
    assert counts == sorted(counts)  # the progress never goes back
    assert all(status.evaluations <= status.planned for status in seen)
    # a free solve without an answer says so (its message), not "nan m (infeasible)"
    assert "free controls done | no vault (not solved here)" in free[-1].line


def test_the_pull_runs_after_the_free_solve_and_leaves_a_poly6_result_poly6(
        easy_job_file, monkeypatch, tmp_path):
    """pull = true: the free solve runs for a poly6 job too, the pull after it from its
    answer; the progress goes on from the free phase's, result.json records the pull
    (its path without knots), and the result stays a poly6 vault even where the free
    answer would be the result of a free job."""
    from mjvault.core.controls import Poly6Torques
    from mjvault.io.rundir import write_optimization
    from mjvault.optimize import direct, exact, free, search
    from mjvault.optimize.workers import Workers

    def nothing(iterations):
        return direct.Outcome(None, math.nan, math.nan, False, math.inf, math.inf, False,
                              "not solved here", iterations, 0.0)

    def fake_direct(self, starts, *, on_iterations=None, interval_s=2.0):
        on_iterations(10)
        return [nothing(10)]

    def fake_free(job, torques, *, step_s, on_iteration, threads):
        for _ in range(250):  # over the free phase's plan
            on_iteration(1)
        return nothing(250), None

    pulled = []

    def fake_pull(job, torques, poly6_job, *, step_s, on_iteration, threads):
        pulled.append(torques)
        for _ in range(10):
            on_iteration(1)
        return nothing(10), [{"factor": 0.1, "height_m": 5.0, "answer": [0.0] * 6}]

    knots = free.NodeTorques(0.05, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    monkeypatch.setattr(Workers, "direct", fake_direct)
    monkeypatch.setattr(exact, "solve_free", fake_free)
    monkeypatch.setattr(exact, "solve_pulled", fake_pull)
    monkeypatch.setattr(search, "free_answer", lambda job, free_solve: knots)
    job = load_job(easy_job_file).replace_settings(
        starts=1, method="direct", direct_from="search", direct_starts=1,
        direct_derivatives="exact", pull=True)
    seen = []
    res = optimize(job, progress=seen.append)
    assert pulled == [knots]  # from the free answer
    phases = [s.phase for s in seen]
    assert phases.index("free") < phases.index("pull")
    free_end = max(s.evaluations for s in seen if s.phase == "free")
    assert all(s.evaluations >= free_end for s in seen if s.phase == "pull")
    counts = [s.evaluations for s in seen]
    assert counts == sorted(counts)
    assert all(status.evaluations <= status.planned for status in seen)
    assert "pull done | poly6 no vault (not solved here)" in seen[-1].line
    assert isinstance(res.torques, Poly6Torques)
    write_optimization(tmp_path, job=job, result=res)
    record = json.loads((tmp_path / "result.json").read_text(encoding="utf-8"))["pull"]
    assert record["message"] == "not solved here"
    assert record["path"] == [{"factor": 0.1, "height_m": 5.0}]
    assert [row.phase for row in res.history][-1] == "pull"


def test_the_second_direct_start_is_the_other_tracker_seeds_screen():
    """With direct_from = "search" the direct starts are the search's best vault, then
    the best vault of each other screened tracker seed (feasible, else least penalised),
    then the continued run's candidates: a second start from another region."""
    from mjvault.optimize.search import direct_starts, screen_vaults
    from mjvault.optimize.state import Run, SearchState

    first, candidate, feasible, penalised = (np.full(21, v) for v in (0.1, 0.2, 0.3, 0.4))
    continued = Run(es=None, best_x=first, best_feasible_x=first)
    other = Run(es=None, best_x=penalised, best_feasible_x=feasible)
    lost = Run(es=None, best_x=penalised)
    state = SearchState(digest="", screened=[continued, other], run=continued,
                        polish_starts=(first, candidate))
    job = Job().replace_settings(method="direct", direct_from="search", direct_starts=2)
    settings = job.settings
    assert [x[0] for x in screen_vaults(state)] == [0.3]  # not the continued run
    assert [x[0] for x in direct_starts(settings, state)] == [0.1, 0.3]
    state.screened = [lost, continued]  # a screen without a feasible vault: its best
    assert [x[0] for x in direct_starts(settings, state)] == [0.1, 0.4]
    three = job.replace_settings(direct_starts=3).settings
    assert [x[0] for x in direct_starts(three, state)] == [0.1, 0.4, 0.2]
    one = job.replace_settings(direct_starts=1).settings
    assert [x[0] for x in direct_starts(one, state)] == [0.1]  # as before
    state.screened = [continued]  # one tracker seed: the candidates, as before
    assert [x[0] for x in direct_starts(settings, state)] == [0.1, 0.2]


# --- independent searches ----------------------------------------------------------------

def test_further_searches_have_their_own_seeds_the_first_the_jobs():
    from mjvault.optimize.search import SEARCH_SEED_MODULUS, search_seed

    assert search_seed(7, 0) == 7
    seeds = {search_seed(s, k) for s in range(1, 11) for k in (1, 2, 3)}
    assert len(seeds) == 30  # no two searches of nearby seeds share one
    assert all(0 <= s < SEARCH_SEED_MODULUS for s in seeds)
    assert search_seed(7, 2) == search_seed(7, 2)


def test_searches_are_checked_by_name_and_one_leaves_digests_alone(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text('[scenario]\nbase = "benchmark"\n\n[optimizer]\nsearches = 0\n',
                    encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape("optimizer.searches: must be ≥ 1, got 0")):
        load_job(path)
    default = Job()
    assert "searches" not in default.identity_dict()["optimizer"]
    assert default.replace_settings(searches=3).digest() != default.digest()


def test_independent_searches_give_the_best_of_their_results_and_resume(
        easy_job_file, tmp_path):
    """searches = 2: the first search is the job itself, the second the job from its
    own seed (each to the bit), checkpointed in search-2/; the result is the better of
    the two with the work of both; a resume of the finished run repeats it."""
    from mjvault.optimize.search import search_seed

    job = load_job(easy_job_file).replace_settings(
        starts=1, seed_evaluations=64, screen_evaluations=32, evaluations=64,
        slsqp_iterations=0, searches=2)
    result = optimize(job, out_dir=tmp_path)
    first, second = result.searches
    for summary, seed in ((first, 1), (second, search_seed(1, 1))):
        alone = optimize(job.replace_settings(searches=1, seed=seed))
        assert (summary.seed, summary.height_m, summary.evaluations) == (
            seed, alone.height_m, alone.evaluations)
    assert first.height_m != second.height_m  # two searches, not one twice
    assert (tmp_path / "search-2" / CHECKPOINT_FILE).is_file()
    assert [first.chosen, second.chosen].count(True) == 1
    chosen = first if first.chosen else second
    assert result.height_m == chosen.height_m
    assert result.seed == 1 and result.evaluations == first.evaluations + second.evaluations
    evals = [row.evaluations for row in result.history]
    assert evals == sorted(evals) and evals[-1] == result.evaluations
    from mjvault.io import rundir

    rundir.write_optimization(tmp_path, job=job, result=result)
    written = json.loads((tmp_path / "result.json").read_text())["searches"]
    assert [(w["seed"], w["height_m"], w["chosen"]) for w in written] == [
        (s.seed, s.height_m, s.chosen) for s in result.searches]
    again = optimize(job, out_dir=tmp_path, resume=True)
    assert comparable(again) == comparable(result)
    assert [dataclasses.replace(s, wall_s=0.0) for s in again.searches] == [
        dataclasses.replace(s, wall_s=0.0) for s in result.searches]
