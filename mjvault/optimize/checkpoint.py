"""Checkpoints of the search: the whole `SearchState`, pickled and written atomically.

A checkpoint resumes only the job (and initial guess) it was written for, and only
with the code version that wrote it: CHECKPOINT_VERSION changes whenever the pickled
classes change or move.
"""

from __future__ import annotations

import os
import pickle

from mjvault.io import atomic, rundir
from mjvault.optimize.state import SearchState

CHECKPOINT_FILE = rundir.CHECKPOINT_FILE
CHECKPOINT_VERSION = 10


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed (missing, corrupt, or from another job)."""


def save(out_dir, state: SearchState, record: dict | None = None) -> None:
    """Write `state` to out_dir/CHECKPOINT_FILE atomically (nothing without out_dir).

    record: what the run belongs to ({"job": Job.as_dict(), "start_torques": ...}), so
    that a resume against another job can say what differs."""
    if out_dir is None:
        return
    payload = {"version": CHECKPOINT_VERSION, "state": state, "record": record}
    atomic.write_bytes_atomically(os.path.join(out_dir, CHECKPOINT_FILE), pickle.dumps(payload))


def load(out_dir, digest: str, record: dict | None = None) -> SearchState:
    """The state checkpointed in out_dir for the job of `digest`; else CheckpointError,
    which names what differs from `record` where the checkpoint has one."""
    path = os.path.join(out_dir, CHECKPOINT_FILE)
    try:
        with open(path, "rb") as fh:
            payload = pickle.load(fh)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint to resume") from None
    except (ImportError, AttributeError) as exc:  # it names a class this code lacks
        raise CheckpointError(f"{path}: not an mjvault checkpoint of version "
                              f"{CHECKPOINT_VERSION} ({type(exc).__name__})") from None
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: not an mjvault checkpoint of version {CHECKPOINT_VERSION}")
    state = payload["state"]
    if not isinstance(state, SearchState):
        raise CheckpointError(f"{path}: corrupt checkpoint (no search state)")
    if state.digest != digest:
        differs = differences(payload.get("record"), record)
        what = f": {differs}" if differs else ""
        raise CheckpointError(f"{path}: checkpoint belongs to a different job or seed{what}")
    return state


def _flat(record: dict) -> dict:
    out = {}
    for section, table in (record.get("job") or {}).items():
        for key, value in table.items():
            if key != "workers":  # workers do not change the result
                out[f"{section}.{key}"] = value
    out["--start torques"] = record.get("start_torques")
    return out


def differences(theirs: dict | None, ours: dict | None, *, most: int = 3) -> str:
    """What differs between two checkpoint records, as "key: X in the checkpoint, Y
    here" (at most `most`, then how many more); "" where either is unknown."""
    if not isinstance(theirs, dict) or not isinstance(ours, dict):
        return ""
    a, b = _flat(theirs), _flat(ours)
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    if not keys:
        return ""

    def show(value):
        return "none" if value is None else ("given" if isinstance(value, list) else repr(value))

    parts = [f"{k} {show(a.get(k))} in the checkpoint, {show(b.get(k))} here" for k in keys[:most]]
    if len(keys) > most:
        parts.append(f"and {len(keys) - most} more")
    return "; ".join(parts)
