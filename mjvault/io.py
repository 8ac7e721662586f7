"""Writing runs to disk: atomic files, JSON without NaN, trajectories as CSV.

A simulation run directory holds

- `trajectory.csv`: header `TRAJECTORY_COLUMNS`, one row per trajectory sample,
  floats in `repr` precision (they read back bit for bit);
- `result.json`: the result summary (height, apex, release, stop reason, energy
  ledger) at the top level, plus `scenario`, `torques` (the TORQUES.json
  structure) and `versions`. Non-finite numbers are written as `null`.

Each file is written to a temporary file in the same directory, flushed to disk and
renamed over its target, so a reader never sees half a file. `result.json` is
renamed last: its presence marks a complete run. If anything fails, the files of
that run are removed again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import platform
import secrets
import tempfile
from pathlib import Path

import numpy as np

from mjvault.result import TRAJECTORY_COLUMNS, VaultResult
from mjvault.scenario import Scenario
from mjvault.torques import Poly6Torques

RESULT_FILE = "result.json"
TRAJECTORY_FILE = "trajectory.csv"


class OutputError(ValueError):
    """An output directory that cannot be created or written. `path` names it."""

    def __init__(self, path, message: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {message}")


def prepare_out_dir(out_dir) -> Path:
    """Create `out_dir` (and its parents) if needed and check that files can be made in it.

    Call it before expensive work so that a bad `--out` fails first. Raises OutputError.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir, prefix=".mjvault-probe-"):
            pass
    except FileExistsError:
        raise OutputError(out_dir, "exists and is not a directory") from None
    except OSError as exc:
        raise OutputError(out_dir, f"cannot write here ({exc.strerror or exc})") from None
    return out_dir


def json_ready(value):
    """`value` with non-finite floats as None and numpy scalars/arrays as plain Python."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return json_ready(value.tolist())
    if value is None or isinstance(value, (str, int)):  # bool is an int
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def dumps_json(value) -> str:
    """Strict JSON text (never NaN/Infinity), two-space indented, trailing newline."""
    return json.dumps(json_ready(value), indent=2, allow_nan=False) + "\n"


def versions() -> dict:
    """Versions of mjvault, its numerical dependencies and Python, for provenance."""
    import mujoco
    import numpy
    import scipy

    from mjvault import __version__, poleforce

    return {
        "mjvault": __version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        # "compiled" or "python": the same results, at different speeds (mjvault.poleforce).
        "pole_force_callback": poleforce.backend(),
    }


def simulation_record(*, scenario: Scenario, torques: Poly6Torques, result: VaultResult,
                      step_check=None) -> dict:
    """The content of `result.json` (before NaN → null).

    step_check: the vault's `simulate.StepCheck`, written as `step_check` with its
    verdict `converged`.
    """
    record = result.summary()
    record["scenario"] = dataclasses.asdict(scenario)
    record["torques"] = torques.to_json_dict()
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


def write_files_atomically(out_dir, files: dict[str, str]) -> tuple[Path, ...]:
    """Write text files (name → content) into `out_dir`, all or none, in the given order."""
    out_dir = Path(out_dir)
    staged = []  # (temporary path, final path)
    placed = []
    try:
        for name, text in files.items():
            staged.append((_write_temp(out_dir, name, text), out_dir / name))
        for tmp, final in staged:
            os.replace(tmp, final)
            placed.append(final)
        _fsync_dir(out_dir)
    except BaseException:
        for tmp, _ in staged:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        for final in placed:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(final)
        raise
    return tuple(final for _, final in staged)


def write_bytes_atomically(path, data: bytes) -> Path:
    """Replace `path` with `data` atomically (a reader sees the old or the new file)."""
    path = Path(path)
    tmp = _write_temp(path.parent, path.name, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def _write_temp(out_dir: Path, name: str, content: str | bytes) -> Path:
    # Not tempfile.mkstemp: its files are private (0600); these get the umask's mode.
    tmp = out_dir / f".{name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def _fsync_dir(path: Path):
    # Makes the renames durable; not every platform can open a directory.
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _as_list(column):
    return column.tolist() if hasattr(column, "tolist") else list(column)


HISTORY_FILE = "history.csv"
TORQUES_FILE = "torques.json"


def history_csv(rows) -> str:
    """CSV text of per-generation rows (dicts with the same keys)."""
    if not rows:
        return "phase,generation,evaluations\n"
    keys = list(rows[0])
    lines = [",".join(keys)]
    for row in rows:
        lines.append(",".join(_cell(row[k]) for k in keys))
    return "\n".join(lines) + "\n"


def _cell(value) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    return repr(float(value))


def write_optimization(out_dir, *, job, result, vault: VaultResult, step_check=None,
                       start_torques: Poly6Torques | None = None):
    """Write an optimisation run: result.json, torques.json, trajectory.csv, history.csv.

    `result` is an `OptimizeResult`, `vault` the re-simulated optimum, `step_check` its
    `simulate.StepCheck` (written as `step_check`, with `converged`), `start_torques` the
    torques the search started from instead of a tracker seed (`start_torques`: null
    when it had none). All or nothing.
    """
    record = simulation_record(scenario=job.scenario, torques=result.torques, result=vault,
                               step_check=step_check)
    record.update({
        "height_m": result.height_m,
        "feasible": result.feasible,
        "max_violation": result.max_violation,
        "constraints": result.constraints,
        "evaluations": result.evaluations,
        "wall_s": result.wall_s,
        "seed": result.seed,
        "job": job.as_dict(),
        "start_torques": None if start_torques is None else start_torques.to_json_dict(),
    })
    files = {
        TORQUES_FILE: dumps_json(result.torques.to_json_dict()),
        TRAJECTORY_FILE: trajectory_csv(vault.trajectory),
        HISTORY_FILE: history_csv(result.history),
        RESULT_FILE: dumps_json(record),
    }
    return write_files_atomically(out_dir, files)
