"""A sweep as a plan: its points (one compensated job each) and their runs.

`load_sweep` reads a sweep file and its base job and builds every point's job before
anything runs, so that a bad value is an error that names it and nothing is written.
Each point × seed is one run: an optimisation of the point's job with that seed and one
worker process of its own (the sweep's parallelism is the cluster's). A warm run is
the point's job started from a neighbouring point's optimum (`optimize --start`).

Run directories, below the sweep directory (`mjvault.io.sweepdir`):
`runs/<parameter>=<value>/seed<N>` and `runs/<parameter>=<value>/warm-from-<value>-<id>`,
where `<id>` is a short hash of the source run's directory.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from mjvault.core.scenario import ScenarioError
from mjvault.core.vaulter.compensation import compensated
from mjvault.core.vaulter.initial import initial_state
from mjvault.io.config import ConfigError
from mjvault.io.sweepfile import SweepFile, checked_values, read_sweep_file
from mjvault.optimize.job import Job, load_job


@dataclasses.dataclass(frozen=True)
class Point:
    index: int  # position among the sweep's values (ascending)
    value: float
    job: Job  # the base job with the parameter set and the take-off compensated

    @property
    def label(self) -> str:
        return value_label(self.value)


@dataclasses.dataclass(frozen=True)
class Sweep:
    file: SweepFile
    job: Job  # the base job as read
    points: tuple[Point, ...]
    seeds: tuple[int, ...]  # optimizer seeds of each point's runs

    @property
    def parameter(self) -> str:
        return self.file.parameter

    def identity(self) -> dict:
        """What makes two sweeps the same sweep (and so may share a directory): the
        parameter and the base job, except its seed and worker count (the seeds are the
        run names, and every run has one worker)."""
        job = self.job.identity_dict()
        for key in ("seed", "workers"):
            job["optimizer"].pop(key)
        return {"parameter": self.parameter, "job": job}


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One optimisation of the sweep: where it goes and how it starts."""

    point: int  # index of its point
    name: str  # seed<N> or warm-from-<value>-<id>
    seed: int
    round: int  # 0 for the seeds; continuation round of a warm run
    warm_from: str | None = None  # the source run's directory, relative to the sweep's

    def rel_dir(self, sweep: Sweep) -> str:
        return run_rel_dir(sweep.parameter, sweep.points[self.point].label, self.name)


def value_label(value: float) -> str:
    """A point's value as written in directory names and tables (12 significant digits)."""
    return f"{value:.12g}"


def run_rel_dir(parameter: str, label: str, name: str) -> str:
    return f"runs/{parameter}={label}/{name}"


def load_sweep(path, *, values=None, seeds: int | None = None, job_file=None) -> Sweep:
    """Read the sweep file at `path` and its base job; build every point.

    values: the points to run instead of the file's (any order; ConfigError names
      `--values`); seeds: the number of seeds per point instead of the file's; job_file:
      the base job's path instead of the file's (e.g. the human job over the benchmark's
      ranges; ConfigError names `--job` if it is not a file).
    ConfigError names the file and key of the first problem: the sweep file's, the base
    job's, or a value whose scenario or take-off is invalid (`sweep.values`).
    """
    sweep_file = read_sweep_file(path)
    source = "sweep.values"
    if values is not None:
        try:
            sweep_file = dataclasses.replace(sweep_file, values=checked_values(values))
        except ValueError as exc:
            raise ConfigError("--values", exc.args[1]) from None
        source = "--values"
    if seeds is not None:
        if seeds < 1:
            raise ConfigError("--seeds", f"must be at least 1, got {seeds}")
        sweep_file = dataclasses.replace(sweep_file, seeds=seeds)
    if job_file is not None:
        job_path = Path(job_file).resolve()
        if not job_path.is_file():
            raise ConfigError("--job", f"{job_file}: no such file")
        sweep_file = dataclasses.replace(sweep_file, job_path=job_path)
    job = load_job(sweep_file.job_path)
    if job.settings.controls != "poly6":
        # A sweep's warm starts and summaries are poly6 torques.
        raise ConfigError("optimizer.controls", f"{sweep_file.job_path}: a sweep's job must "
                          f"have poly6 controls, got {job.settings.controls!r}")
    points = []
    for index, value in enumerate(sweep_file.values):
        try:
            scenario = compensated(job.scenario, sweep_file.parameter, value)
            initial_state(scenario)  # the budget must pay for the take-off
        except ScenarioError as exc:
            message = str(exc).removeprefix(f"{exc.field}: ")
            field = "sweep.job" if exc.field == "posture" else source
            raise ConfigError(field, f"{value:g}: {exc.field}: {message}",
                              path=None if source == "--values" else sweep_file.path) from None
        points.append(Point(index, value, dataclasses.replace(job, scenario=scenario)))
    first = job.settings.seed
    return Sweep(sweep_file, job, tuple(points),
                 tuple(range(first, first + sweep_file.seeds)))


def seed_runs(sweep: Sweep) -> list[RunSpec]:
    """Every point × seed, point by point."""
    return [RunSpec(point=p.index, name=f"seed{s}", seed=s, round=0)
            for p in sweep.points for s in sweep.seeds]


def warm_run(sweep: Sweep, point: int, source_rel: str, source_point: int, round_: int) -> RunSpec:
    """The run of `point` from the optimum in `source_rel` (a run of `source_point`)."""
    digest = hashlib.sha256(source_rel.encode()).hexdigest()[:6]
    label = sweep.points[source_point].label
    return RunSpec(point=point, name=f"warm-from-{label}-{digest}", seed=sweep.seeds[0],
                   round=round_, warm_from=source_rel)


def run_job(sweep: Sweep, spec: RunSpec) -> Job:
    """The job a run optimises: its point's, with its seed and one worker process."""
    return sweep.points[spec.point].job.replace_settings(seed=spec.seed, workers=1)


def run_dir(sweep_dir, sweep: Sweep, spec: RunSpec) -> Path:
    return Path(sweep_dir) / spec.rel_dir(sweep)
