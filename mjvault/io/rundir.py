"""The run directory: writing it and reading it back, in one place.

A simulation run directory holds

- `trajectory.csv`: header `TRAJECTORY_COLUMNS`, one row per trajectory sample,
  floats in `repr` precision (they read back bit for bit);
- `result.json`: the result summary (height, apex, release, stop reason, energy
  ledger) at the top level, plus `scenario`, `torques` (the TORQUES.json
  structure) and `versions`. Non-finite numbers are written as `null`.

An optimisation run adds `torques.json` and `history.csv` (and the optimiser's
checkpoint). Files are written atomically (`mjvault.io.atomic`); `result.json` is
renamed last, so its presence marks a complete run. `load_run` checks what the
renderer and the plots rely on and raises `RunDirError` naming the file and field of
the first problem.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import platform
from pathlib import Path

import numpy as np

from mjvault.core.controls import Poly6Torques
from mjvault.core.result import TRAJECTORY_COLUMNS, VaultResult, joint_work
from mjvault.core.scenario import Scenario, ScenarioError
from mjvault.io.atomic import prepare_out_dir, write_files_atomically
from mjvault.io.jsonio import dumps_json

RESULT_FILE = "result.json"
TRAJECTORY_FILE = "trajectory.csv"
HISTORY_FILE = "history.csv"
TORQUES_FILE = "torques.json"
CHECKPOINT_FILE = "checkpoint.pkl"  # the optimiser's (mjvault.optimize.checkpoint)
# Summary keys every run carries; `energy` is the energy ledger.
REQUIRED_KEYS = ("height_m", "apex_x_m", "release_time_s", "stop_reason", "scenario")


class RunDirError(ValueError):
    """A run directory that cannot be read.

    field: the file, or the file and key (`result.json: height_m`,
    `trajectory.csv: chord_m`); None when the directory itself is missing.
    run_dir: the directory. The message reads "RUN_DIR: field: what is wrong".
    """

    def __init__(self, field: str | None, message: str, *, run_dir=None):
        self.field = field
        self.message = message
        self.run_dir = None if run_dir is None else str(run_dir)
        parts = [p for p in (self.run_dir, field, message) if p]
        super().__init__(": ".join(parts))


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """One run read back from disk.

    trajectory: column name -> array (n_rows,), columns `TRAJECTORY_COLUMNS`, the rows of
      `trajectory.csv` (one per integration step, the release instant last).
    history: column name -> array (n_rows,) of `history.csv` (one row per CMA-ES
      generation, polish start and choice: `mjvault.optimize.history`), floats with
      empty cells as NaN, text columns (`phase`) as strings; None when the run has no
      optimisation history.
    result: the whole `result.json` object, for fields not lifted out here.
    """

    path: Path
    scenario: Scenario
    height_m: float
    apex_x_m: float
    release_time_s: float
    stop_reason: str
    energy: dict
    result: dict = dataclasses.field(repr=False)
    trajectory: dict[str, np.ndarray] = dataclasses.field(repr=False)
    history: dict[str, np.ndarray] | None = dataclasses.field(repr=False, default=None)

    @property
    def duration_s(self) -> float:
        """Time of the last trajectory row (the release instant of a complete vault), s."""
        return float(self.trajectory["t_s"][-1])

    @property
    def complete(self) -> bool:
        return self.stop_reason == "released"

    def title(self) -> str:
        """One line naming the vault: height and release, or how an incomplete one ended."""
        if self.complete:
            return f"{self.height_m:.2f} m vault, release at {self.release_time_s:.2f} s"
        if self.result.get("feasible"):
            # The apex within the feasibility tolerance short of the box: a vault.
            return (f"{self.height_m:.2f} m vault, feasible, ending {self.stop_reason} at "
                    f"{self.duration_s:.2f} s")
        return (f"incomplete vault ({self.stop_reason} at {self.duration_s:.2f} s), "
                f"height objective {self.height_m:.2f} m")


def load_run(run_dir) -> Run:
    """Read `run_dir`; RunDirError names the first missing or invalid file or field."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirError(None, "no such directory", run_dir=run_dir)
    try:
        result = _read_result(run_dir / RESULT_FILE)
        scenario = _scenario(result["scenario"])
        trajectory = _read_trajectory(run_dir / TRAJECTORY_FILE)
        history_path = run_dir / HISTORY_FILE
        history = _read_history(history_path) if history_path.is_file() else None
    except RunDirError as exc:
        raise RunDirError(exc.field, exc.message, run_dir=run_dir) from None
    return Run(
        path=run_dir,
        scenario=scenario,
        height_m=result["height_m"],
        apex_x_m=result["apex_x_m"],
        release_time_s=result["release_time_s"],
        stop_reason=result["stop_reason"],
        energy=result.get("energy") or {},
        result=result,
        trajectory=trajectory,
        history=history,
    )


def _scenario(fields: dict) -> Scenario:
    try:
        return Scenario(**fields)
    except ScenarioError as exc:
        message = str(exc).split(": ", 1)[-1]
        raise RunDirError(f"{RESULT_FILE}: scenario.{exc.field}", message) from None
    except TypeError as exc:  # unknown or missing Scenario field
        raise RunDirError(f"{RESULT_FILE}: scenario", str(exc)) from None


def _read_result(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDirError(RESULT_FILE, "missing (not a run directory?)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDirError(RESULT_FILE, f"cannot read ({exc})") from None
    try:
        result = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RunDirError(RESULT_FILE, f"not valid JSON: {exc}") from None
    if not isinstance(result, dict):
        raise RunDirError(RESULT_FILE, "must be a JSON object")
    for key in REQUIRED_KEYS:
        if key not in result:
            raise RunDirError(f"{RESULT_FILE}: {key}", "missing")
    for key in ("height_m", "apex_x_m", "release_time_s"):
        value = result[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RunDirError(f"{RESULT_FILE}: {key}", f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise RunDirError(f"{RESULT_FILE}: {key}", f"must be finite, got {value!r}")
        result[key] = float(value)
    if not isinstance(result["stop_reason"], str):
        raise RunDirError(f"{RESULT_FILE}: stop_reason", "must be a string")
    if not isinstance(result["scenario"], dict):
        raise RunDirError(f"{RESULT_FILE}: scenario", "must be an object")
    return result


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with path.open(encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise RunDirError(path.name, "missing") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RunDirError(path.name, f"cannot read ({exc})") from None
    if not rows:
        raise RunDirError(path.name, "empty (no header)")
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if r]
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise RunDirError(
                f"{path.name}: row {i + 1}", f"has {len(row)} values, header has {len(header)}"
            )
    return header, body


def _read_trajectory(path: Path) -> dict[str, np.ndarray]:
    header, body = _read_csv(path)
    missing = [c for c in TRAJECTORY_COLUMNS if c not in header]
    if missing:
        raise RunDirError(f"{TRAJECTORY_FILE}: {missing[0]}", "column missing")
    if len(body) < 2:
        raise RunDirError(TRAJECTORY_FILE, f"needs at least 2 rows, has {len(body)}")
    columns = {}
    for name in TRAJECTORY_COLUMNS:
        j = header.index(name)
        try:
            columns[name] = np.array([float(row[j]) for row in body])
        except ValueError:
            raise RunDirError(f"{TRAJECTORY_FILE}: {name}", "holds a non-numeric value") from None
    t = columns["t_s"]
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)):
        raise RunDirError(f"{TRAJECTORY_FILE}: t_s", "must be finite and increasing")
    return columns


def _read_history(path: Path) -> dict[str, np.ndarray]:
    """The columns of `history.csv`: numbers (empty cells NaN), else strings."""
    header, body = _read_csv(path)
    columns = {}
    for j, name in enumerate(header):
        cells = [row[j] for row in body]
        try:
            columns[name] = np.array([float(c) if c != "" else math.nan for c in cells])
        except ValueError:
            columns[name] = np.array(cells, dtype=str)
    return columns


# ---------------------------------------------------------------------------------------
# Writing.

def versions() -> dict:
    """Versions of mjvault, its numerical dependencies and Python, for provenance."""
    import mujoco
    import numpy
    import scipy

    from mjvault import __version__
    from mjvault.core.sim import poleforce

    return {
        "mjvault": __version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        # "compiled" or "python": the same results, at different speeds (mjvault.core.sim.poleforce).
        "pole_force_callback": poleforce.backend(),
    }


def simulation_record(*, scenario: Scenario, torques: Poly6Torques, result: VaultResult,
                      step_check=None) -> dict:
    """The content of `result.json` (before NaN → null).

    step_check: the vault's `simulate.StepCheck`, written as `step_check` with its
    verdict `converged`.
    """
    record = result.summary()
    record["joints"] = joint_work(result.trajectory, scenario.body_mass_kg)
    record["scenario"] = dataclasses.asdict(scenario)
    # A muscle vaulter's shoulder and hip controls are activations (T = a T_max): its
    # torques carry `units` that say so.
    record["torques"] = torques.to_json_dict(scenario.actuators)
    record["versions"] = versions()
    if step_check is not None:
        record["step_check"] = {**dataclasses.asdict(step_check), "converged": step_check.converged}
    return record


def trajectory_csv(trajectory: dict) -> str:
    """CSV text of a trajectory dict (column → 1-D array), columns `TRAJECTORY_COLUMNS`."""
    missing = [c for c in TRAJECTORY_COLUMNS if c not in trajectory]
    if missing:
        raise ValueError(f"trajectory lacks columns {missing}")
    columns = [[float(v) for v in _as_list(trajectory[c])] for c in TRAJECTORY_COLUMNS]
    lengths = {len(col) for col in columns}
    if len(lengths) != 1:
        raise ValueError(f"trajectory columns differ in length: {sorted(lengths)}")
    lines = [",".join(TRAJECTORY_COLUMNS)]
    lines.extend(",".join(map(repr, row)) for row in zip(*columns))
    return "\n".join(lines) + "\n"


def write_simulation(out_dir, *, scenario: Scenario, torques: Poly6Torques, result: VaultResult,
                     step_check=None):
    """Write `trajectory.csv` and `result.json` of one vault into `out_dir`.

    step_check: the vault's `simulate.StepCheck`, written as `step_check`. Returns the
    paths written (trajectory, result). Either both files are replaced or, on any
    error, neither is left behind.
    """
    out_dir = prepare_out_dir(out_dir)
    record = simulation_record(scenario=scenario, torques=torques, result=result,
                               step_check=step_check)
    files = {
        TRAJECTORY_FILE: trajectory_csv(result.trajectory),
        RESULT_FILE: dumps_json(record),
    }
    return write_files_atomically(out_dir, files)


def _as_list(column):
    return column.tolist() if hasattr(column, "tolist") else list(column)


def history_csv(rows, columns) -> str:
    """CSV text of history rows: records with an attribute per name of `columns`.

    None is an empty cell, floats are written in `repr` precision.
    """
    lines = [",".join(columns)]
    for row in rows:
        lines.append(",".join(_cell(getattr(row, k)) for k in columns))
    return "\n".join(lines) + "\n"


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return str(value)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    return repr(float(value))


def _solve_record(outcome) -> dict:
    """How one solve (a `direct.Outcome`) ended, for result.json."""
    return {"height_m": outcome.height_m, "feasible": outcome.feasible,
            "max_violation": outcome.max_violation, "converged": outcome.success,
            "message": outcome.message, "iterations": outcome.iterations}


def write_optimization(out_dir, *, job, result, start_torques: Poly6Torques | None = None):
    """Write an optimisation run: result.json, torques.json, trajectory.csv, history.csv.

    `result` is an `OptimizeResult` (`mjvault.optimize.search`): its optimum's vault and
    step check (written as `step_check`, with `converged`) and its history.
    `start_torques`: the torques the search started from instead of a tracker seed
    (`start_torques`: null when it had none). All or nothing.
    """
    vault = result.vault
    record = simulation_record(scenario=job.scenario, torques=result.torques, result=vault,
                               step_check=result.step_check)
    record.update({
        "height_m": result.height_m,
        "feasible": result.feasible,
        "max_violation": result.max_violation,
        "constraints": result.constraints,
        "evaluations": result.evaluations,
        "wall_s": result.wall_s,
        "seed": result.seed,
        "job": job.as_dict(),
        "start_torques": None if start_torques is None else start_torques.to_json_dict(
            job.scenario.actuators),
    })
    if getattr(result, "direct", ()):
        # Each direct solve (method = "direct"): its answer re-simulated by single
        # shooting, how the solve ended, and its stages (relaxed, tightened) with the
        # rounds (transcriptions) of each: where its time went.
        record["direct"] = [{
            "height_m": o.height_m, "transcription_height_m": o.transcription_height_m,
            "feasible": o.feasible, "max_violation": o.max_violation, "defect": o.defect,
            "converged": o.success, "message": o.message, "iterations": o.iterations,
            "wall_s": o.wall_s,
            "stages": [dataclasses.asdict(stage) for stage in o.stages]}
            for o in result.direct]
        # The levels those solves converged to and how likely another start finds a
        # new one (mjvault.optimize.levels; expected_optima null while undefined).
        record["levels"] = result.levels.as_dict()
    if getattr(result, "free", ()):
        # controls = "free" (or pull): the free solve from the poly6 optimum, and the gap.
        outcome, space, poly6_height = result.free
        record["free"] = {
            **_solve_record(outcome),
            "wall_s": outcome.wall_s,
            # (no space where the poly6 vault it started from did not release)
            "knots": None if space is None else space.knots,
            "step_s": None if space is None else space.step_s,
            "poly6_height_m": poly6_height, "gap_m": outcome.height_m - poly6_height,
            # (the result is the free answer where feasible and converged at the step)
            "chosen": not isinstance(result.torques, Poly6Torques),
            "stages": [dataclasses.asdict(stage) for stage in outcome.stages]}
    if getattr(result, "pull", ()):
        # pull = true: the free answer pulled into poly6 (exact.solve_pulled), each
        # factor's free answer (its distance from the poly6 profiles allowed and reached,
        # on the job's grid) and the poly6 solve from the last.
        outcome, path, seconds = result.pull
        record["pull"] = {
            **_solve_record(outcome),
            "wall_s": seconds,  # (the whole pull; its poly6 solve's stages each have theirs)
            "path": [dict(step) for step in path],
            "stages": [dataclasses.asdict(stage) for stage in outcome.stages]}
    if getattr(result, "searches", ()):
        # Each independent search (optimizer.searches > 1): its seed and own result;
        # the checkpoint of search k + 1 is in search-<k + 1>/ (the first's here).
        record["searches"] = [dataclasses.asdict(summary) for summary in result.searches]
    files = {
        TORQUES_FILE: dumps_json(result.torques.to_json_dict(job.scenario.actuators)),
        TRAJECTORY_FILE: trajectory_csv(vault.trajectory),
        HISTORY_FILE: history_csv(result.history, result.history_columns),
        RESULT_FILE: dumps_json(record),
    }
    return write_files_atomically(out_dir, files)


# Files of a run directory: what `optimize` and `simulate` write (result.json last,
# removed first), the optimiser's checkpoint, and what --render and --plot add.
RUN_FILES = (RESULT_FILE, TORQUES_FILE, TRAJECTORY_FILE, HISTORY_FILE, CHECKPOINT_FILE,
             "vault.mp4")
FIGURE_NAMES = ("torques", "powers", "energy", "kinogram", "convergence")


def run_files(run_dir) -> list[Path]:
    """The files of a run that `run_dir` holds (empty for a fresh directory)."""
    run_dir = Path(run_dir)
    return [run_dir / name for name in RUN_FILES if (run_dir / name).is_file()]


def remove_run(run_dir) -> None:
    """Remove the run `run_dir` holds (result.json first, so it never looks complete),
    the checkpoints of its further searches (search-*/, removed where then empty), and
    the figures `mjvault plot` made of it; nothing else."""
    run_dir = Path(run_dir)
    for path in run_files(run_dir):
        path.unlink()
    for search in sorted(run_dir.glob("search-*")):
        if (search / CHECKPOINT_FILE).is_file():
            (search / CHECKPOINT_FILE).unlink()
        if search.is_dir() and not any(search.iterdir()):
            search.rmdir()
    figures = run_dir / "figures"
    for name in FIGURE_NAMES:
        for ext in ("png", "svg"):
            target = figures / f"{name}.{ext}"
            if target.is_file():
                target.unlink()
