"""Reading a run directory back: `result.json` + `trajectory.csv` (+ `history.csv`).

A run directory is what `mjvault simulate --out DIR` (and the optimiser) writes; see
`mjvault.io`. `load_run` checks what the renderer and the plots rely on and raises
`RunDirError` naming the file and field of the first problem.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from mjvault.result import TRAJECTORY_COLUMNS
from mjvault.scenario import Scenario, ScenarioError

RESULT_FILE = "result.json"
TRAJECTORY_FILE = "trajectory.csv"
HISTORY_FILE = "history.csv"
# Summary keys every run carries (DESIGN §5.5); `energy` is the ledger.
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
    history: column name -> array (n_generations,) of the numeric columns of
      `history.csv`, or None when the run has no optimisation history.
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
    """Numeric columns of `history.csv`; text columns are left out."""
    header, body = _read_csv(path)
    columns = {}
    for j, name in enumerate(header):
        try:
            columns[name] = np.array([float(row[j]) if row[j] != "" else math.nan for row in body])
        except ValueError:
            continue
    return columns
