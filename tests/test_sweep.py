"""Sweeps without a cluster: the sweep file, the plan, the continuation rule and the
driver (`mjvault.sweep.run.run_sweep`) with an executor whose runs are made up, so the
rounds of continuation, resuming and failures are checked in a second or two."""

import concurrent.futures
import csv
import json
import random
import shutil
import time
from pathlib import Path

import pytest
from conftest import TINY_OPTIMIZER

from mjvault.core.controls import Poly6Torques
from mjvault.core.vaulter.compensation import compensated
from mjvault.io import rundir, sweepdir
from mjvault.io.config import ConfigError
from mjvault.io.jsonio import json_ready
from mjvault.io.sweepfile import read_sweep_file
from mjvault.sweep import continuation
from mjvault.sweep.plan import load_sweep, run_job, seed_runs
from mjvault.sweep.run import SweepDirError, check_sweep_dir, run_sweep
from mjvault.sweep.summary import RunRecord, read_record

REPO = Path(__file__).resolve().parents[1]
SWEEPS = REPO / "optimize" / "sweeps"


def write_sweep(tmp_path, body, name="sweep.toml"):
    job = tmp_path / "job.toml"
    if not job.exists():
        job.write_text('[scenario]\nbase = "benchmark"\n' + TINY_OPTIMIZER, encoding="utf-8")
    path = tmp_path / name
    path.write_text('[sweep]\njob = "job.toml"\n' + body, encoding="utf-8")
    return path


# --- the sweep files ----------------------------------------------------------------


@pytest.mark.parametrize(("name", "parameter", "first", "last", "count"), [
    ("stiffness", "pole_stiffness_Nm2", 2247.0, 2797.0, 23),
    ("length", "pole_length_m", 4.195, 4.845, 27),
    ("height", "body_height_m", 1.6975, 1.9425, 15),
    ("mass", "body_mass_kg", 63.0, 93.0, 11),
    ("takeoff", "takeoff_angle_deg", 2.0, 21.0, 20),
])
def test_the_shipped_sweeps_span_the_thesis_ranges_and_a_step_beyond(name, parameter, first,
                                                                     last, count):
    sweep = load_sweep(SWEEPS / f"{name}.toml")
    assert sweep.parameter == parameter
    values = sweep.file.values
    assert (values[0], values[-1], len(values)) == (first, last, count)
    assert sweep.file.job_path == (REPO / "optimize" / "benchmark_single_shooting.toml").resolve()
    # Every point's job is the base job with the take-off compensated, and nothing else.
    for point in sweep.points:
        assert point.job.scenario == compensated(sweep.job.scenario, parameter, point.value)
        assert point.job.settings == sweep.job.settings
    assert sweep.seeds == (1, 2, 3)


@pytest.mark.parametrize(("body", "field"), [
    ('parameter = "timestep_s"\nvalues = [0.01]\n', "sweep.parameter"),
    ('parameter = "body_mass_kg"\n', "sweep.values"),
    ('parameter = "body_mass_kg"\nvalues = []\n', "sweep.values"),
    ('parameter = "body_mass_kg"\nvalues = [70, 70]\n', "sweep.values"),
    ('parameter = "body_mass_kg"\nvalues = [70, "x"]\n', "sweep.values"),
    ('parameter = "body_mass_kg"\nvalues = [70]\nstart = 60\n', "sweep.start"),
    ('parameter = "body_mass_kg"\nstart = 60\nstop = 70\n', "sweep.step"),
    ('parameter = "body_mass_kg"\nstart = 60\nstop = 70\nstep = -1\n', "sweep.step"),
    ('parameter = "body_mass_kg"\nstart = 70\nstop = 60\nstep = 1\n', "sweep.stop"),
    ('parameter = "body_mass_kg"\nvalues = [70]\nseeds = 0\n', "sweep.seeds"),
    ('parameter = "body_mass_kg"\nvalues = [70]\ncontinuation_tolerance = 1.5\n',
     "sweep.continuation_tolerance"),
    ('parameter = "body_mass_kg"\nvalues = [70]\ncontinuation_rounds = -1\n',
     "sweep.continuation_rounds"),
    ('parameter = "body_mass_kg"\nvalues = [70]\nsteps = 3\n', "sweep.steps"),
    ('parameter = "body_mass_kg"\nvalues = [70, 500]\n', "sweep.values"),  # out of range
])
def test_a_bad_sweep_file_names_its_key(tmp_path, body, field):
    with pytest.raises(ConfigError) as exc:
        load_sweep(write_sweep(tmp_path, body))
    assert exc.value.field == field
    assert str(tmp_path / "sweep.toml") in str(exc.value)


def test_a_missing_base_job_is_named(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[sweep]\njob = "nowhere.toml"\nparameter = "body_mass_kg"\nvalues = [70]\n')
    with pytest.raises(ConfigError) as exc:
        read_sweep_file(path)
    assert exc.value.field == "sweep.job" and "nowhere.toml" in str(exc.value)


def test_a_bad_base_job_is_named_in_its_own_file(tmp_path):
    (tmp_path / "job.toml").write_text("[optimizer]\nseed = -1\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_sweep(write_sweep(tmp_path, 'parameter = "body_mass_kg"\nvalues = [70]\n'))
    assert exc.value.field == "optimizer.seed" and "job.toml" in str(exc.value)


def test_values_and_seeds_from_the_command_line(tmp_path):
    path = write_sweep(tmp_path, 'parameter = "body_mass_kg"\nvalues = [66, 72]\nseeds = 2\n')
    sweep = load_sweep(path, values=(80.0, 70.0), seeds=3)
    assert sweep.file.values == (70.0, 80.0)  # ascending: neighbours are adjacent values
    assert sweep.seeds == (1, 2, 3)
    with pytest.raises(ConfigError) as dup:
        load_sweep(path, values=(70.0, 70.0))
    assert dup.value.field == "--values"
    with pytest.raises(ConfigError) as bad:
        load_sweep(path, values=(70.0, 500.0))
    assert bad.value.field == "--values" and "body_mass_kg" in str(bad.value)


def test_another_base_job_from_the_command_line(tmp_path):
    """`--job` sweeps another job over the file's values (the human job over the
    benchmark's ranges): its points are that job's, and its identity is another sweep's,
    so it cannot share a directory with the file's own job."""
    path = write_sweep(tmp_path, 'parameter = "body_mass_kg"\nvalues = [66, 72]\n')
    human = REPO / "optimize" / "human.toml"
    sweep = load_sweep(path, job_file=human)
    assert sweep.file.job_path == human.resolve()
    assert [p.job.scenario.actuators for p in sweep.points] == ["muscle", "muscle"]
    assert [p.job.scenario.body_mass_kg for p in sweep.points] == [66.0, 72.0]
    own = load_sweep(path)
    assert own.points[0].job.scenario.actuators != "muscle"
    assert sweep.identity() != own.identity()
    with pytest.raises(ConfigError) as exc:
        load_sweep(path, job_file=tmp_path / "nowhere.toml")
    assert exc.value.field == "--job" and "nowhere.toml" in str(exc.value)


def test_a_start_stop_step_range_has_no_rounding_noise(tmp_path):
    sweep = load_sweep(write_sweep(
        tmp_path, 'parameter = "pole_length_m"\nstart = 4.22\nstop = 4.32\nstep = 0.025\n'))
    assert sweep.file.values == (4.22, 4.245, 4.27, 4.295, 4.32)
    assert [p.label for p in sweep.points] == ["4.22", "4.245", "4.27", "4.295", "4.32"]


def test_each_run_has_one_worker_and_its_own_seed(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, 'parameter = "body_mass_kg"\nvalues = [66, 72]\n'
                                             'seeds = 2\n'))
    specs = seed_runs(sweep)
    assert [s.rel_dir(sweep) for s in specs] == [
        "runs/body_mass_kg=66/seed1", "runs/body_mass_kg=66/seed2",
        "runs/body_mass_kg=72/seed1", "runs/body_mass_kg=72/seed2"]
    job = run_job(sweep, specs[1])
    assert (job.settings.seed, job.settings.workers) == (2, 1)


# --- the continuation rule ----------------------------------------------------------


def record(rel, height, feasible=True):
    return RunRecord(rel_dir=rel, height_m=height, feasible=feasible, max_violation=0.0,
                     stop_reason="released", release_time_s=1.0, energy_gain_J_per_kg=0.0,
                     strategy="Upwards", power_strategy="Two Peaks", shoulder_power_peaks=2,
                     evaluations=1, wall_s=1.0)


def test_a_point_far_below_a_neighbour_or_infeasible_is_continued():
    best = {0: record("a", 7.0), 1: record("b", 6.9), 2: record("c", 7.5), 3: None}
    # 6.9 is within 2 % of 7.0 but more than 2 % below 7.5.
    assert continuation.sources(1, 4, best.get, set(), 0.02) == [(2, best[2])]
    assert continuation.sources(1, 4, best.get, {"c"}, 0.02) == []  # tried already
    assert continuation.sources(1, 4, best.get, set(), 0.1) == []
    # No feasible run: continued from every neighbour that has one.
    assert continuation.sources(3, 4, best.get, set(), 0.02) == [(2, best[2])]
    assert continuation.sources(0, 4, best.get, set(), 0.02) == []
    assert continuation.flagged(None, best[0], 0.02)
    assert not continuation.flagged(best[0], best[1], 0.02)


def test_an_infeasible_stretch_is_continued_from_the_feasible_points_at_both_ends():
    best = {0: record("a", 7.0), 1: None, 2: None, 3: None, 4: record("e", 7.2)}
    for point in (1, 2, 3):
        assert continuation.sources(point, 5, best.get, set(), 0.02) == [(0, best[0]),
                                                                        (4, best[4])]
    assert continuation.sources(2, 5, best.get, {"e"}, 0.02) == [(0, best[0])]
    # A farther point the decision reads is not finished: no decision yet.
    assert continuation.sources(1, 5, best.get, set(), 0.02, lambda j: j != 3) is None
    # A feasible point is compared with its neighbours only.
    best = {0: record("a", 8.0), 1: None, 2: record("c", 7.0), 3: None}
    assert continuation.sources(2, 4, best.get, set(), 0.02) == []


# --- the driver, with made-up runs ----------------------------------------------------

# Outcomes (height, feasible) by point value and run: a seed, or a warm start named by
# its source's value and run name.
OUTCOMES = {
    (10.0, "seed1"): (7.0, True), (10.0, "seed2"): (7.2, True),
    (12.0, "seed1"): (5.0, False), (12.0, "seed2"): (5.5, False),
    (14.0, "seed1"): (6.0, True), (14.0, "seed2"): (5.9, True),
    (16.0, "seed1"): (7.5, True), (16.0, "seed2"): (7.45, True),
    # round 1
    (12.0, ("10", "seed2")): (7.2, True), (12.0, ("14", "seed1")): (6.0, False),
    (14.0, ("16", "seed1")): (7.4, True),
    # round 2: 7.2 at 12 is now more than 2 % below 14's 7.4
    (12.0, ("14", "warm")): (7.3, True),
}


class MadeUpRuns(concurrent.futures.Executor):
    """Writes each run as a finished run directory with the outcome of OUTCOMES, in a
    thread pool that finishes them in a shuffled order."""

    def __init__(self, template: Path, *, seed=0, fail=(), lost_after=(), outcomes=None):
        self.template = template
        self.outcomes = OUTCOMES if outcomes is None else outcomes
        self.pool = concurrent.futures.ThreadPoolExecutor(3)
        self.random = random.Random(seed)
        self.fail = set(fail)
        self.lost_after = set(lost_after)  # runs whose worker is lost once they are written
        self.tasks = []

    def submit(self, fn, task):
        self.tasks.append(task)
        delay = self.random.uniform(0.0, 0.02)
        return self.pool.submit(self.run, task, delay)

    def run(self, task, delay):
        time.sleep(delay)
        if task.rel_dir in self.fail:
            raise RuntimeError("the worker was lost")
        value, name = task.record["value"], task.rel_dir.rsplit("/", 1)[1]
        key = name
        if task.record["warm_start"] is not None:
            source = task.record["warm_start"].split("/")
            key = (source[1].split("=")[1], "warm" if "warm" in source[2] else source[2])
            # The warm run starts from the source's optimum.
            source_torques = json.loads((Path(task.sweep_dir) / task.record["warm_start"]
                                         / "torques.json").read_text())
            assert task.start_torques == Poly6Torques.from_json_dict(source_torques)
        height, feasible = self.outcomes[(value, key)]
        out = Path(task.sweep_dir) / task.rel_dir
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(self.template / "trajectory.csv", out / "trajectory.csv")
        result = json.loads((self.template / "result.json").read_text())
        result.update(height_m=height, feasible=feasible, max_violation=0.0 if feasible else 0.5,
                      evaluations=10, wall_s=1.0, job=task.job.as_dict())
        torques = Poly6Torques(hand=(0.0,) * 6 + (height,))
        (out / "torques.json").write_text(json.dumps(torques.to_json_dict()))
        (out / "result.json").write_text(json.dumps(result))
        if task.rel_dir in self.lost_after:
            raise RuntimeError("the worker was lost")
        return read_record(task.sweep_dir, task.rel_dir)


@pytest.fixture
def angle_sweep(tmp_path):
    return load_sweep(write_sweep(tmp_path, 'parameter = "takeoff_angle_deg"\n'
                                            'values = [10, 12, 14, 16]\nseeds = 2\n'))


def stable(summary):
    """The summary without what differs between two sweeps of the same runs."""
    runs = [{k: v for k, v in r.items() if k != "wall_s"} for r in summary["runs"]]
    return json.dumps(json_ready({**summary, "runs": runs}), sort_keys=True)


def test_continuation_walks_the_curve_in_rounds(angle_sweep, tmp_path, released_run_dir):
    executor = MadeUpRuns(released_run_dir)
    report = run_sweep(angle_sweep, tmp_path / "out", executor)
    summary = report.summary
    warm = {(r["value"], r["warm_start"]) for r in summary["runs"] if r["warm_start"]}
    assert warm == {
        (12.0, "runs/takeoff_angle_deg=10/seed2"),
        (12.0, "runs/takeoff_angle_deg=14/seed1"),
        (14.0, "runs/takeoff_angle_deg=16/seed1"),
        (12.0, next(r["run_dir"] for r in summary["runs"]
                    if r["value"] == 14.0 and r["warm_start"])),
    }
    points = {p["value"]: p for p in summary["points"]}
    assert summary["points_continued"] == [12.0, 14.0]
    assert points[12.0]["best_height_m"] == 7.3 and points[12.0]["improved_by_continuation"]
    assert points[14.0]["best_height_m"] == 7.4
    assert points[16.0]["best_seed_run"] == "runs/takeoff_angle_deg=16/seed1"
    assert points[16.0]["seed_spread"] == pytest.approx(0.05 / 7.5)
    assert points[16.0]["seeds_agree"] is True and points[10.0]["seeds_agree"] is False
    assert (report.ran, report.skipped, report.failed) == (12, 0, 0)
    # Streamed to disk: the files hold the same summary.
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert stable(on_disk) == stable(summary)
    with open(tmp_path / "out" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12
    for column in ("parameter", "value", "seed", "height_m", "feasible", "max_violation",
                   "strategy", "power_strategy", "release_time_s", "energy_gain_J_per_kg",
                   "warm_start", "run_dir"):
        assert column in rows[0]
    assert sum(r["best_of_point"] == "true" for r in rows) == 4

    # The same runs finishing in other orders give the same decisions.
    for seed in (1, 2):
        again = run_sweep(angle_sweep, tmp_path / f"out{seed}", MadeUpRuns(released_run_dir,
                                                                           seed=seed))
        assert stable(again.summary).replace(f"out{seed}", "out") == stable(summary)

    # Run again into the same directory: everything is finished, nothing runs.
    nothing = MadeUpRuns(released_run_dir)
    rerun = run_sweep(angle_sweep, tmp_path / "out", nothing)
    assert nothing.tasks == [] and (rerun.ran, rerun.skipped) == (0, 12)
    assert stable(rerun.summary) == stable(summary)


# 12 and 14 fail in every seed and from every start.
STRETCH = {**{(v, k): (5.0, False) for v in (12.0, 14.0)
              for k in ("seed1", "seed2", ("10", "seed2"), ("16", "seed1"))},
           (10.0, "seed1"): (7.0, True), (10.0, "seed2"): (7.2, True),
           (16.0, "seed1"): (7.5, True), (16.0, "seed2"): (7.45, True)}


def test_an_infeasible_stretch_is_reported_with_warm_starts_from_both_ends(
        angle_sweep, tmp_path, released_run_dir):
    summary = run_sweep(angle_sweep, tmp_path / "out",
                        MadeUpRuns(released_run_dir, outcomes=STRETCH)).summary
    points = {p["value"]: p for p in summary["points"]}
    for value in (12.0, 14.0):
        assert not points[value]["feasible"]
        assert sorted(points[value]["warm_starts"]) == [
            "runs/takeoff_angle_deg=10/seed2", "runs/takeoff_angle_deg=16/seed1"]
        assert points[value]["least_violation"] == 0.5
    again = run_sweep(angle_sweep, tmp_path / "again",
                      MadeUpRuns(released_run_dir, seed=3, outcomes=STRETCH)).summary
    assert stable(again).replace("again", "out") == stable(summary)


def test_a_failed_run_is_recorded_and_tried_again(angle_sweep, tmp_path, released_run_dir):
    lost = "runs/takeoff_angle_deg=16/seed2"
    first = run_sweep(angle_sweep, tmp_path / "out", MadeUpRuns(released_run_dir, fail={lost}))
    assert first.failed == 1
    failure = json.loads((tmp_path / "out" / lost / sweepdir.FAILURE_FILE).read_text())
    assert failure == {"error": "RuntimeError: the worker was lost"}
    row = next(r for r in first.summary["runs"] if r["run_dir"] == lost)
    assert row["status"] == "failed"
    finished = {p: (tmp_path / "out" / p / "result.json").read_bytes()
                for p in (r["run_dir"] for r in first.summary["runs"] if r["status"] == "finished")}

    again = MadeUpRuns(released_run_dir)
    second = run_sweep(angle_sweep, tmp_path / "out", again)
    assert [t.rel_dir for t in again.tasks] == [lost]
    assert second.failed == 0
    assert not (tmp_path / "out" / lost / sweepdir.FAILURE_FILE).exists()
    for path, content in finished.items():  # finished runs are never written again
        assert (tmp_path / "out" / path / "result.json").read_bytes() == content


def test_a_run_lost_after_it_finished_counts_as_finished(angle_sweep, tmp_path,
                                                         released_run_dir):
    # The worker writes result.json and is lost before it reports: the run is finished,
    # and the summary is the one of a sweep that lost nothing.
    lost = "runs/takeoff_angle_deg=16/seed1"
    report = run_sweep(angle_sweep, tmp_path / "out",
                       MadeUpRuns(released_run_dir, lost_after={lost}))
    assert report.failed == 0
    assert not (tmp_path / "out" / lost / sweepdir.FAILURE_FILE).exists()
    whole = run_sweep(angle_sweep, tmp_path / "whole", MadeUpRuns(released_run_dir))
    assert stable(report.summary) == stable(whole.summary).replace("whole", "out")


def test_a_directory_of_another_sweep_or_a_run_is_refused(angle_sweep, tmp_path,
                                                          released_run_dir):
    run_sweep(angle_sweep, tmp_path / "out", MadeUpRuns(released_run_dir))
    check_sweep_dir(angle_sweep, tmp_path / "out")  # the same sweep: fine
    other = load_sweep(write_sweep(tmp_path, 'parameter = "body_mass_kg"\nvalues = [70]\n',
                                   name="other.toml"))
    with pytest.raises(SweepDirError) as exc:
        check_sweep_dir(other, tmp_path / "out")
    assert "parameter 'takeoff_angle_deg' there, 'body_mass_kg' here" in str(exc.value)
    (tmp_path / "job.toml").write_text('[scenario]\nbase = "benchmark"\n'
                                       + TINY_OPTIMIZER.replace("popsize = 4", "popsize = 6"))
    changed = load_sweep(tmp_path / "sweep.toml")
    with pytest.raises(SweepDirError) as job:
        check_sweep_dir(changed, tmp_path / "out")
    assert "job.optimizer.popsize 4 there, 6 here" in str(job.value)
    with pytest.raises(SweepDirError, match="optimisation run"):
        check_sweep_dir(angle_sweep, released_run_dir)
    assert rundir.run_files(tmp_path / "out") == []


def test_a_feasible_vault_that_ends_within_tolerance_short_of_the_box_is_classified(tmp_path):
    """The feasibility tolerance lets a vault whose apex is a hair short of the box
    (stop reason "fell_back") count as feasible; its strategy is read as any vault's,
    and an infeasible one that fell back has none."""
    import json as _json

    from conftest import example_torques

    from mjvault.core.scenario import BENCHMARK
    from mjvault.core.sim.simulator import Simulator
    from mjvault.io import rundir

    result = Simulator(BENCHMARK).run(example_torques())
    rundir.write_simulation(tmp_path / "run", scenario=BENCHMARK, torques=example_torques(),
                            result=result)
    path = tmp_path / "run" / "result.json"
    for feasible, classified in ((True, True), (False, False)):
        d = _json.loads(path.read_text())
        d.update(stop_reason="fell_back", complete=False, feasible=feasible)
        path.write_text(_json.dumps(d))
        record = read_record(tmp_path, "run")
        assert (record.strategy is not None) is classified


def test_the_height_figure_keeps_its_axis_on_the_feasible_heights():
    """One absurd infeasible run (a diverged vault reported 5e10 m) is drawn at the top
    edge; the axis stays on the feasible points' scale."""
    from mjvault.viz.sweepplots import height_figure

    def run(value, height, feasible, strategy="Upwards"):
        return {"value": value, "height_m": height, "feasible": feasible, "warm_start": "",
                "strategy": strategy if feasible else None, "status": "finished"}

    summary = {
        "parameter": "pole_stiffness_Nm2", "points_feasible": 2,
        "points": [{"value": 1.0, "feasible": True, "best_height_m": 7.5},
                   {"value": 2.0, "feasible": True, "best_height_m": 7.8}],
        "runs": [run(1.0, 7.5, True), run(2.0, 7.8, True), run(2.0, 5.3e10, False)],
    }
    ax = height_figure(summary).axes[0]
    low, high = ax.get_ylim()
    assert low == 0.0 and 9.0 < high < 11.0
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("drawn at the edge" in label for label in labels)
