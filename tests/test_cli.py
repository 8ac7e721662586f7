"""The `mjvault` command line, run as a real subprocess, and the files it writes."""

import csv
import dataclasses
import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_OPTIMIZER

import mjvault
from mjvault import cli
from mjvault.core.controls import Poly6Torques
from mjvault.core.result import TRAJECTORY_COLUMNS, EnergyLedger, VaultResult
from mjvault.core.scenario import BENCHMARK
from mjvault.io import atomic, rundir

REPO = Path(__file__).resolve().parents[1]
# Single shooting: the tests of the search and polish, and the job files that vary it.
BENCHMARK_TOML = REPO / "optimize" / "benchmark_single_shooting.toml"
# The subprocess imports the same mjvault as this test session (installed or source tree).
PACKAGE_PARENT = str(Path(mjvault.__file__).resolve().parents[1])
BENCHMARK_POLE = ["--length", "4.57", "--stiffness", "2522"]

# Modules of the real simulation still being written; the guard goes once they exist.
_PENDING = [
    m
    for m in ("mjvault.core.sim.simulator", "mjvault.core.pole.elastica", "mjvault.core.pole.poletable")
    if importlib.util.find_spec(m) is None
]
needs_simulate = pytest.mark.skipif(
    bool(_PENDING), reason=f"the real simulation needs {', '.join(_PENDING)}, not written yet"
)


def run(*args, cwd, timeout=120):
    env = {k: v for k, v in os.environ.items() if k != "MJVAULT_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [PACKAGE_PARENT, env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", "mjvault", *map(str, args)],
        check=False,
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_usage_error(proc, field):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("mjvault: ")
    assert field in lines[0], lines[0]
    assert proc.stdout == ""


def write_torques(path, data):
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


def zero_torques_dict():
    return Poly6Torques().to_json_dict()


# --- mjvault pole ---------------------------------------------------------------------


def test_pole_json_benchmark(tmp_path):
    proc = run(
        "pole", *BENCHMARK_POLE, "--chord", "4.0", "--tip-moment", "100", "--json", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    record = json.loads(proc.stdout)
    assert record["status"] == "ok"
    for key in (
        "force_N",
        "energy_J",
        "force_chord_angle_rad",
        "base_tangent_rad",
        "tip_tangent_rad",
    ):
        assert math.isfinite(record[key]), key
    assert record["force_N"] > 0
    assert record["energy_J"] > 0
    assert (record["length_m"], record["stiffness_Nm2"]) == (4.57, 2522.0)
    assert (record["chord_m"], record["tip_moment_Nm"]) == (4.0, 100.0)


def test_pole_text(tmp_path):
    proc = run("pole", *BENCHMARK_POLE, "--chord", "4.0", "--tip-moment", "0", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "status         ok" in proc.stdout
    assert " N," in proc.stdout and " J" in proc.stdout


@pytest.mark.parametrize(
    "args, field",
    [
        (["--length", "0", "--stiffness", "2522", "--chord", "4", "--tip-moment", "0"], "--length"),
        (
            ["--length", "-4.57", "--stiffness", "2522", "--chord", "4", "--tip-moment", "0"],
            "--length",
        ),
        (
            ["--length", "nan", "--stiffness", "2522", "--chord", "4", "--tip-moment", "0"],
            "--length",
        ),
        (
            [*BENCHMARK_POLE[:2], "--stiffness", "0", "--chord", "4", "--tip-moment", "0"],
            "--stiffness",
        ),
        (
            [*BENCHMARK_POLE[:2], "--stiffness", "-2522", "--chord", "4", "--tip-moment", "0"],
            "--stiffness",
        ),
        (
            [*BENCHMARK_POLE[:2], "--stiffness", "nan", "--chord", "4", "--tip-moment", "0"],
            "--stiffness",
        ),
        ([*BENCHMARK_POLE, "--chord", "5", "--tip-moment", "0"], "--chord"),
        ([*BENCHMARK_POLE, "--chord", "0", "--tip-moment", "0"], "--chord"),
        ([*BENCHMARK_POLE, "--chord", "-1", "--tip-moment", "0"], "--chord"),
        ([*BENCHMARK_POLE, "--chord", "nan", "--tip-moment", "0"], "--chord"),
        ([*BENCHMARK_POLE, "--chord", "4", "--tip-moment", "nan"], "--tip-moment"),
        ([*BENCHMARK_POLE, "--chord", "four", "--tip-moment", "0"], "--chord"),
        ([*BENCHMARK_POLE, "--tip-moment", "0"], "--chord"),
    ],
)
def test_pole_bad_input(tmp_path, args, field):
    assert_usage_error(run("pole", *args, "--json", cwd=tmp_path), field)


def test_pole_chord_message(tmp_path):
    proc = run("pole", *BENCHMARK_POLE, "--chord", "5", "--tip-moment", "100", cwd=tmp_path)
    assert proc.stderr == "mjvault: --chord: must be at most --length (4.57), got 5\n"


def test_pole_at_full_length_is_straight(tmp_path):
    # The documented status, not an input error: a chord equal to the length is a
    # straight pole, which carries no compressive load.
    proc = run("pole", *BENCHMARK_POLE, "--chord", "4.57", "--tip-moment", "0", "--json",
               cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert json.loads(proc.stdout)["status"] == "straight"


def test_pole_without_solution_reports_status(tmp_path):
    # A strongly negative tip moment at a nearly straight chord would reverse the bow.
    args = ["pole", *BENCHMARK_POLE, "--chord", "4.5", "--tip-moment", "-3000"]
    proc = run(*args, "--json", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    record = json.loads(proc.stdout)
    assert record["status"] == "reverse_bend"
    assert all(record[key] is None for key in cli.POLE_OUTPUTS)
    proc = run(*args, cwd=tmp_path)
    assert proc.returncode == 1
    assert "reverse_bend" in proc.stdout


def test_no_command_and_version(tmp_path):
    assert_usage_error(run(cwd=tmp_path), "command")
    proc = run("--version", cwd=tmp_path)
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"mjvault {mjvault.__version__}"


# --- mjvault simulate: bad input ------------------------------------------------------


@pytest.fixture
def torques_file(tmp_path):
    return write_torques(tmp_path / "torques.json", zero_torques_dict())


def assert_nothing_written(out):
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())


@pytest.mark.parametrize(
    "toml, field",
    [
        ("[scenario]\npole_lenght_m = 4.6\n", "scenario.pole_lenght_m"),
        ("[scenario]\npole_stiffness_Nm2 = -2522.0\n", "scenario.pole_stiffness_Nm2"),
        ("[scenario]\nbody_mass_kg = nan\n", "scenario.body_mass_kg"),
        ("[scenario]\ntimestep_s = '5 ms'\n", "scenario.timestep_s"),
        ("[scenario]\n[optimiser]\n", "optimiser"),
        ("[scenario\n", "scenario.toml"),
    ],
)
def test_simulate_bad_scenario(tmp_path, torques_file, toml, field):
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(toml, encoding="utf-8")
    out = tmp_path / "out"
    assert_usage_error(
        run("simulate", scenario, "--torques", torques_file, "--out", out, cwd=tmp_path), field
    )
    assert_nothing_written(out)


def test_simulate_missing_scenario_file(tmp_path, torques_file):
    out = tmp_path / "out"
    proc = run("simulate", "missing.toml", "--torques", torques_file, "--out", out, cwd=tmp_path)
    assert_usage_error(proc, "missing.toml")
    assert_nothing_written(out)


def _torques_with(edit):
    data = zero_torques_dict()
    edit(data)
    return data


@pytest.mark.parametrize(
    "content, field",
    [
        ("{not json", "not valid JSON"),
        ("", "not valid JSON"),
        (_torques_with(lambda d: d.update(basis="bspline")), "basis"),
        (_torques_with(lambda d: d["coefficients"].pop("hip")), "coefficients.hip"),
        (_torques_with(lambda d: d["coefficients"].update(hand=[0.0] * 6)), "coefficients.hand"),
        (
            _torques_with(lambda d: d["coefficients"]["shoulder"].__setitem__(3, "x")),
            "coefficients.shoulder[3]",
        ),
        (json.dumps(zero_torques_dict()).replace("0.0", "NaN", 1), "coefficients.hand[0]"),
        ([0.0] * 21, "torques"),
    ],
)
def test_simulate_bad_torques(tmp_path, content, field):
    torques = write_torques(tmp_path / "torques.json", content)
    out = tmp_path / "out"
    proc = run("simulate", "--torques", torques, "--out", out, cwd=tmp_path)
    assert_usage_error(proc, field)
    assert "torques.json" in proc.stderr
    assert_nothing_written(out)


def test_simulate_missing_torques_file(tmp_path):
    out = tmp_path / "out"
    proc = run("simulate", "--torques", "nope.json", "--out", out, cwd=tmp_path)
    assert_usage_error(proc, "nope.json")
    assert_nothing_written(out)


@pytest.mark.parametrize("under_file", [True, False])
def test_simulate_unwritable_out(tmp_path, torques_file, under_file):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory", encoding="utf-8")
    out = blocker / "out" if under_file else blocker
    proc = run("simulate", "--torques", torques_file, "--out", out, cwd=tmp_path)
    assert_usage_error(proc, "--out")
    assert blocker.read_text(encoding="utf-8") == "not a directory"


def test_simulate_requires_torques_and_out(tmp_path):
    assert_usage_error(run("simulate", "--out", tmp_path / "o", cwd=tmp_path), "--torques")
    assert_usage_error(run("simulate", "--torques", "t.json", cwd=tmp_path), "--out")


# --- mjvault simulate: writing (a stand-in simulation, in process) ---------------------


def fake_result(n_rows=12, stop_reason="released") -> VaultResult:
    t = np.linspace(0.0, 0.011, n_rows)
    trajectory = {name: t * (i + 1) + 0.1 for i, name in enumerate(TRAJECTORY_COLUMNS)}
    trajectory["t_s"] = t
    trajectory["pole_force_N"] = np.where(t > 0.005, np.nan, 1000.0 + t)
    ledger = EnergyLedger(4106.16, 4000.0, 100.0, 1.0, -2.0, 0.5)
    return VaultResult(
        height_m=6.5,
        apex_x_m=0.4,
        release_time_s=float(t[-1]),
        release_chord_m=4.43,
        min_chord_m=3.1,
        stop_reason=stop_reason,
        ledger=ledger,
        trajectory=trajectory,
    )


@pytest.fixture
def fake_simulate(monkeypatch):
    calls = []

    import mjvault.core.sim.simulator as real

    class Simulator:
        def __init__(self, scenario):
            self.scenario = scenario

        def run(self, torques):
            calls.append((self.scenario, torques))
            return fake_result()

        def step_check(self, torques, result=None):
            return real.StepCheck(self.scenario.timestep_s / 4, 6.5004, 4e-4, 2e-4, 1e-5)

    module = types.ModuleType("mjvault.core.sim.simulator")
    module.Simulator = Simulator
    module.STEP_CHECK_HEIGHT_M = real.STEP_CHECK_HEIGHT_M
    module.STEP_CHECK_LEDGER_FRACTION = real.STEP_CHECK_LEDGER_FRACTION
    monkeypatch.setitem(sys.modules, "mjvault.core.sim.simulator", module)
    return calls


def test_simulate_writes_the_run(tmp_path, torques_file, fake_simulate, capsys):
    job = BENCHMARK_TOML  # a job file ([optimizer], [bounds]) is a scenario file too
    out = tmp_path / "runs" / "one"
    assert cli.main(["simulate", str(job), "--torques", str(torques_file), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "6.5000 m" in stdout and "released" in stdout and "residual" in stdout
    assert ("step check      height +0.40 mm at a quarter step (under 1 mm: met); ledger "
            "residual 0.020% of the initial energy (at most 0.1%: met)") in stdout
    ((scenario, torques),) = fake_simulate
    assert scenario == BENCHMARK and torques == Poly6Torques()
    assert sorted(p.name for p in out.iterdir()) == ["result.json", "trajectory.csv"]

    text = (out / "result.json").read_text(encoding="utf-8")
    assert "NaN" not in text
    record = json.loads(text)
    assert record["height_m"] == 6.5
    assert record["energy"]["residual_J"] == pytest.approx(100.0 + 4000.0 - 4106.16 - (-0.5))
    assert record["scenario"]["pole_stiffness_Nm2"] == 2522.0
    assert record["torques"] == zero_torques_dict()
    assert set(record["versions"]) == {"mjvault", "mujoco", "numpy", "scipy", "python",
                                       "pole_force_callback"}
    assert record["step_check"] == {"timestep_s": 0.0025, "height_m": 6.5004,
                                    "height_change_m": 4e-4, "residual_fraction": 2e-4,
                                    "fine_residual_fraction": 1e-5, "converged": True}

    with open(out / "trajectory.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    expected = fake_result().trajectory
    columns = np.array(rows[1:], dtype=float).T
    for name, column in zip(TRAJECTORY_COLUMNS, columns):
        np.testing.assert_array_equal(column, expected[name])  # repr precision: bit for bit


def test_default_scenario_is_the_benchmark(tmp_path, torques_file, fake_simulate, capsys):
    assert cli.main(["simulate", "--torques", str(torques_file), "--out", str(tmp_path)]) == 0
    assert fake_simulate[0][0] is BENCHMARK


def test_json_has_null_not_nan(tmp_path):
    result = fake_result(stop_reason="pole_no_solution")
    result = dataclasses.replace(result, height_m=float("nan"), release_time_s=float("inf"))
    _, path = rundir.write_simulation(
        tmp_path, scenario=BENCHMARK, torques=Poly6Torques(), result=result
    )
    record = json.loads(path.read_text(encoding="utf-8"))
    assert record["height_m"] is None and record["release_time_s"] is None
    assert record["stop_reason"] == "pole_no_solution"
    assert record["scenario"]["initial_energy_J"] is None


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    real_replace = os.replace
    calls = []

    def replace_then_fail(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace_then_fail)
    with pytest.raises(OSError):
        rundir.write_simulation(
            tmp_path, scenario=BENCHMARK, torques=Poly6Torques(), result=fake_result()
        )
    assert list(tmp_path.iterdir()) == []


def test_bad_trajectory_is_an_unexpected_error(tmp_path, torques_file, monkeypatch, capsys):
    broken = fake_result()
    del broken.trajectory["feet_z_m"]
    import mjvault.core.sim.simulator as real

    class Simulator:
        def __init__(self, scenario):
            pass

        def run(self, torques):
            return broken

        def step_check(self, torques, result=None):
            return real.StepCheck(0.0025, 6.5, 0.0, 0.0, 0.0)

    module = types.ModuleType("mjvault.core.sim.simulator")
    module.Simulator = Simulator
    monkeypatch.setitem(sys.modules, "mjvault.core.sim.simulator", module)
    monkeypatch.delenv("MJVAULT_DEBUG", raising=False)
    out = tmp_path / "out"
    assert cli.main(["simulate", "--torques", str(torques_file), "--out", str(out)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "feet_z_m" in err[0]
    assert_nothing_written(out)
    monkeypatch.setenv("MJVAULT_DEBUG", "1")
    with pytest.raises(ValueError, match="feet_z_m"):
        cli.main(["simulate", "--torques", str(torques_file), "--out", str(out)])


# --- mjvault simulate: the real simulation --------------------------------------------


@needs_simulate
def test_simulate_benchmark_end_to_end(tmp_path):
    # A constant hand torque of 300 N m keeps the pole bent for most of a second.
    data = zero_torques_dict()
    data["coefficients"]["hand"][-1] = 300.0
    torques = write_torques(tmp_path / "torques.json", data)
    out = tmp_path / "run"
    proc = run("simulate", BENCHMARK_TOML, "--torques", torques, "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "height" in proc.stdout
    text = (out / "result.json").read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    record = json.loads(text)
    for key in (
        "height_m",
        "apex_x_m",
        "release_time_s",
        "stop_reason",
        "energy",
        "scenario",
        "torques",
        "versions",
        "step_check",
    ):
        assert key in record, key
    assert "step check" in proc.stdout
    assert record["step_check"]["timestep_s"] == 0.0025
    assert isinstance(record["step_check"]["converged"], bool)
    assert set(record["energy"]) >= {
        "initial_J",
        "vaulter_final_J",
        "pole_final_J",
        "work_hand_J",
        "work_shoulder_J",
        "work_hip_J",
        "residual_J",
    }
    with open(out / "trajectory.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    assert len(rows) - 1 >= 10
    assert float(rows[-1][0]) == record["release_time_s"]
    assert sorted(p.name for p in out.iterdir()) == ["result.json", "trajectory.csv"]


def test_readme_lists_the_trajectory_columns():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    listed = readme.split("`trajectory.csv`: one row")[1].split("\n\n")[0]
    assert re.findall(r"`(\w+)`", listed) == list(TRAJECTORY_COLUMNS)


# --- what a first-time user trips on -------------------------------------------------


def test_huge_coefficients_are_bad_input_and_write_nothing(tmp_path):
    torques = write_torques(tmp_path / "huge.json", {
        "basis": "poly6",
        "coefficients": {"hand": [1e300, 0, 0, 0, 0, 0, 0], "shoulder": [0] * 7, "hip": [0] * 7}})
    out = tmp_path / "new" / "out"
    proc = run("simulate", "--torques", torques, "--out", out, cwd=tmp_path)
    assert_usage_error(proc, "coefficients.hand")
    assert not (tmp_path / "new").exists()
    start = run("optimize", BENCHMARK_TOML, "--start", torques, "--out", out, cwd=tmp_path)
    assert_usage_error(start, "--start")
    assert "coefficients.hand" in start.stderr
    assert not (tmp_path / "new").exists()


def test_a_failed_run_removes_the_directories_it_made(tmp_path, torques_file, monkeypatch):
    import mjvault.core.sim.simulator as real

    class Broken:
        def __init__(self, scenario):
            pass

        def run(self, torques):
            raise RuntimeError("broken")

    module = types.ModuleType("mjvault.core.sim.simulator")
    module.Simulator = Broken
    module.STEP_CHECK_HEIGHT_M = real.STEP_CHECK_HEIGHT_M
    module.STEP_CHECK_LEDGER_FRACTION = real.STEP_CHECK_LEDGER_FRACTION
    monkeypatch.setitem(sys.modules, "mjvault.core.sim.simulator", module)
    monkeypatch.delenv("MJVAULT_DEBUG", raising=False)
    kept = tmp_path / "kept"
    kept.mkdir()
    out = kept / "a" / "b"
    assert cli.main(["simulate", "--torques", str(torques_file), "--out", str(out)]) == 1
    assert kept.is_dir() and not any(kept.iterdir())  # a directory it did not make stays


def test_a_bad_workers_value_is_named_where_it_was_given(tmp_path):
    job = tmp_path / "job.toml"
    job.write_text(BENCHMARK_TOML.read_text(encoding="utf-8").replace(
        "workers = 2", "workers = 0"), encoding="utf-8")
    proc = run("optimize", job, "--out", tmp_path / "out", cwd=tmp_path)
    assert_usage_error(proc, "optimizer.workers")
    assert "--workers" not in proc.stderr
    flag = run("optimize", BENCHMARK_TOML, "--workers", "0", "--out", tmp_path / "out",
               cwd=tmp_path)
    assert_usage_error(flag, "--workers")


def test_without_a_compiler_the_command_says_so(tmp_path, torques_file):
    env_cache = tmp_path / "cache"
    proc = subprocess.run(
        [sys.executable, "-m", "mjvault", "simulate", "--torques", str(torques_file),
         "--out", str(tmp_path / "out")],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
        check=False,
        env={**os.environ, "MJVAULT_CACHE_DIR": str(env_cache), "CC": str(tmp_path / "no-cc"),
             "PYTHONPATH": os.pathsep.join(filter(None, [PACKAGE_PARENT,
                                                         os.environ.get("PYTHONPATH")]))})
    assert proc.returncode == 0, proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if "C compiler" in x]
    assert "runs in Python" in line and "apt-get install gcc" in line


def test_plot_without_out_names_the_run_directory(tmp_path, run_dir):
    copy = tmp_path / "run"
    copy.mkdir()
    for name in ("result.json", "trajectory.csv"):
        (copy / name).write_bytes((run_dir / name).read_bytes())
    (copy / "figures").write_text("not a directory")
    proc = run("plot", copy, cwd=tmp_path)
    assert_usage_error(proc, "RUN_DIR")
    assert "--out" not in proc.stderr


TINY_OPTIMIZE = "[scenario]\nbase = \"benchmark\"\n" + TINY_OPTIMIZER


def test_optimize_refuses_a_directory_holding_another_run(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_OPTIMIZE, encoding="utf-8")
    out = tmp_path / "run"
    first = run("optimize", job, "--out", out, "--quiet", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    # The summary says what feasible means, and history.csv counts starts from 1 as
    # the progress lines do.
    assert "feasible at most 0.001" in first.stdout
    with open(out / "history.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["start"] for r in rows if r["phase"] in ("seed", "screen")} == {"1"}
    assert rows[-1]["phase"] in ("slsqp", "select")  # the polish is marked
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert {"result.json", "checkpoint.pkl"} <= set(before)

    # Into the same directory, again: refused, nothing touched, both ways on named.
    again = run("optimize", job, "--out", out, "--seed", "4", "--quiet", cwd=tmp_path)
    assert_usage_error(again, "--out")
    assert "--resume" in again.stderr and "--overwrite" in again.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before

    # --resume against another seed says which key differs, and how.
    other = run("optimize", job, "--out", out, "--seed", "4", "--resume", "--quiet", cwd=tmp_path)
    assert_usage_error(other, "--resume")
    assert "optimizer.seed 1 in the checkpoint, 4 here" in other.stderr

    # --overwrite replaces the run: the old files go first, the new run is complete.
    replaced = run("optimize", job, "--out", out, "--seed", "4", "--overwrite", "--quiet",
                   cwd=tmp_path)
    assert replaced.returncode == 0, replaced.stderr
    record = json.loads((out / "result.json").read_text(encoding="utf-8"))
    assert record["seed"] == 4
    both = run("optimize", job, "--out", out, "--resume", "--overwrite", cwd=tmp_path)
    assert_usage_error(both, "--overwrite")


def test_optimize_shows_progress_in_every_phase_off_a_terminal(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_OPTIMIZE, encoding="utf-8")
    proc = run("optimize", job, "--out", tmp_path / "run", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.startswith("optimize ")]
    # Plain lines (no terminal): each with the whole job's share done and its ETA, and
    # a line in every phase the search went through.
    assert lines and all("%" in x and "ETA" in x for x in lines[:-1]), proc.stderr
    assert "\r" not in proc.stderr
    for phase in ("seed", "screen", "slsqp"):
        assert any(f"| {phase}" in x for x in lines), (phase, lines)


def test_ctrl_c_ends_the_optimisation_with_one_line(tmp_path):
    import signal
    import time

    env = {k: v for k, v in os.environ.items() if k != "MJVAULT_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [PACKAGE_PARENT, env.get("PYTHONPATH")]))
    job = tmp_path / "job.toml"
    job.write_text(BENCHMARK_TOML.read_text(encoding="utf-8"), encoding="utf-8")
    # A background job of a non-interactive shell inherits SIGINT ignored, and so would
    # the command, which then installs no handler. A caught signal is reset to the
    # default at exec: catch it here while the command starts.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "mjvault", "optimize", str(job), "--out",
             str(tmp_path / "run"), "--workers", "2"],
            cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    deadline = time.monotonic() + 120
    while not (tmp_path / "run" / "checkpoint.pkl").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    # As Ctrl-C on a terminal: to the whole process group, the pool's workers included.
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "ForkPoolWorker" not in err, err
    assert err.splitlines()[-1] == "mjvault: interrupted"


def test_zero_torques_fall_back_through_the_command(tmp_path, torques_file):
    proc = run("simulate", "--torques", torques_file, "--out", tmp_path / "zero", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "zero" / "result.json").read_text(encoding="utf-8"))
    assert record["stop_reason"] == "fell_back" and record["complete"] is False
    assert record["apex_x_m"] < 0.0 and "fell_back" in proc.stdout


@pytest.mark.slow
def test_validate_beam_chain_shows_its_progress(tmp_path):
    # The whole dynamic comparison runs (about a minute, several on a busy machine).
    proc = run("validate", "beam-chain", "--links", "8,16", "--json", cwd=tmp_path, timeout=1200)
    assert proc.returncode == 0, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.startswith("validate beam-chain")]
    assert any("static chain of 8 links" in x for x in lines)
    assert any("chain vault 18 of 18" in x for x in lines), lines
    json.loads(proc.stdout)


def test_removing_a_run_removes_its_further_searches_checkpoints_and_nothing_else(tmp_path):
    """--overwrite's removal (rundir.remove_run): the run's files and search-*/ of
    independent searches (optimizer.searches), emptied directories removed; a file of
    the user's in one stays, with its directory."""
    from mjvault.io import rundir

    (tmp_path / rundir.CHECKPOINT_FILE).write_bytes(b"x")
    for k in (2, 3):
        (tmp_path / f"search-{k}").mkdir()
        (tmp_path / f"search-{k}" / rundir.CHECKPOINT_FILE).write_bytes(b"x")
    (tmp_path / "search-3" / "notes.txt").write_text("mine", encoding="utf-8")
    rundir.remove_run(tmp_path)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == [
        "search-3", "search-3/notes.txt"]
