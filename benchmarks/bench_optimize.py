"""Reliability and cost of the optimisation over seeds and initial guesses.

1. Seeds: the benchmark job (optimize/benchmark.toml as it is) for seeds 1..N. Reports
   the fraction of feasible optima, height mean/min/max, the spread (max − min)/mean,
   evaluations, wall and CPU time per run, and the evaluations and wall time until the
   best feasible height first came within 1 % of the final one (from the history rows).
2. Initial guesses (the thesis' robustness test, its Fig. 24): the final torques of
   the first seed (with the job's own settings) in the node basis
   (mjvault.optimize.basis.NodeBasis), each of the 21 coordinates scaled by a seeded random factor in [0.6, 1.4], and the open-loop
   phases (CMA-ES, then SLSQP) run from there with the job's seed
   (`optimize(job, initial_torques=guess)`).

The machine's speed is measured before and after (`reference_vault_ms`: one
evaluation of examples/example_torques.json on the benchmark, in this process, the
fastest of five rounds of 50): on a shared virtual machine it can change by a factor of
two within an hour, and wall times are only comparable at the same reference speed.

CPU time counts this process and its worker processes as the kernel accounts them (on
a contended virtual machine that can read well below the idle figure). The machine's
load average is printed: wall times on a shared machine are only comparable at a
load ≲ workers. For
the guesses, "start m" and "start g" are the height and the largest normalised
constraint violation of the scaled guess itself. "dt/4 mm" and "ledger%" are each
optimum's step check, which the result carries (`OptimizeResult.step_check`, inside the
timing: the optimum simulated again at a quarter of the step): the change of its height
when the step is quartered and its energy-ledger residual over the initial energy,
against the criteria 1 mm and 0.1 %.

3. Methods (`--methods single_shooting,direct`): the seeds of step 1 for each optimiser
   method in turn, in this process, and per seed the ratio of the heights and of the
   wall times against the first method (the guesses use the job's own method). A
   direct method may name its NLP solver: `direct:ipopt`, `direct:slsqp`. A method may
   also be a job file (`optimize/benchmark_single_shooting.toml`): its optimiser
   settings, on the scenario and bounds of --job, which it must share.

    python benchmarks/bench_optimize.py [--seeds 10] [--first-seed 1] [--guesses 10]
        [--workers 2] [--methods single_shooting,direct:slsqp,direct:ipopt] [--json FILE]
    python benchmarks/bench_optimize.py --first-seed 71 \
        --methods optimize/benchmark_single_shooting.toml,optimize/benchmark.toml
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

from mjvault.core.controls import Poly6Torques
from mjvault.core.sim import poleforce
from mjvault.core.sim.simulator import STEP_CHECK_HEIGHT_M, STEP_CHECK_LEDGER_FRACTION
from mjvault.optimize.basis import NodeBasis
from mjvault.optimize.job import DIRECT_SOLVERS, METHODS, Job, load_job
from mjvault.optimize.problem import evaluate
from mjvault.optimize.search import optimize

ROOT = pathlib.Path(__file__).resolve().parents[1]
GUESS_FACTORS = (0.6, 1.4)  # thesis Fig. 24
NEAR_FINAL = 0.01  # "within 1 % of the final height"


@dataclasses.dataclass(frozen=True)
class Run:
    label: str
    seed: int
    feasible: bool
    height_m: float
    release_time_s: float
    apex_x_m: float
    evaluations: int
    wall_s: float
    cpu_s: float
    evaluations_to_1pct: int | None
    wall_to_1pct_s: float | None
    start_height_m: float | None = None  # the initial guess's own vault (guesses only)
    start_max_violation: float | None = None
    # The optimum again at a quarter step (OptimizeResult.step_check).
    step_change_mm: float | None = None
    ledger_residual_pct: float | None = None
    # controls = "free": the poly6 optimum the free solve started from, and the free
    # solve's own wall (the run's wall less it: what the poly6 job would have taken).
    poly6_height_m: float | None = None
    free_wall_s: float | None = None
    # pull = true: the pull's wall (the free solve before it and the poly6 solve in it).
    pull_wall_s: float | None = None


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # reaped pool workers
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _near_final(result) -> tuple[int | None, float | None]:
    """First history row whose best feasible height is within 1 % of the final one."""
    if not result.feasible:
        return None, None
    target = (1.0 - NEAR_FINAL) * result.height_m
    for row in result.history:
        h = row.best_height_m
        if row.phase == "free" and math.isfinite(row.height_m):
            h = row.height_m  # the free answer (feasible; best_height_m is the poly6 one)
        if math.isfinite(h) and h >= target:
            return row.evaluations, row.wall_s
    return None, None


def _run(label, job: Job, initial_torques=None, start=None) -> tuple[Run, object]:
    cpu0, t0 = _cpu_s(), time.perf_counter()
    res = optimize(job, initial_torques=initial_torques)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    evals_1, wall_1 = _near_final(res)
    check = res.step_check
    free_result = job.settings.controls == "free"  # (a poly6 job with pull solves it too)
    run = Run(label, job.settings.seed, res.feasible, res.height_m, res.release_time_s,
              res.apex_x_m, res.evaluations, wall, cpu, evals_1, wall_1,
              None if start is None else start.height_m,
              None if start is None else start.max_violation,
              1e3 * check.height_change_m, 100.0 * check.residual_fraction,
              poly6_height_m=res.free[2] if res.free and free_result else None,
              free_wall_s=res.free[0].wall_s if res.free and free_result else None,
              pull_wall_s=res.pull[2] if res.pull else None)
    return run, res


def scaled_guess(job: Job, torques: Poly6Torques, rng: np.random.Generator) -> Poly6Torques:
    """`torques` with each node-basis coordinate scaled by a factor drawn in [0.6, 1.4]."""
    b = job.bounds
    basis = NodeBasis(job.settings.basis_duration_s,
                      (b.hand_torque_Nm, b.shoulder_torque_Nm, b.hip_torque_Nm))
    x = basis.from_torques(torques)
    return basis.to_torques(x * rng.uniform(*GUESS_FACTORS, size=x.shape))


def run_from_guess(label, job: Job, guess: Poly6Torques) -> Run:
    """The open-loop phases of `job` started from `guess`."""
    run, _ = _run(label, job, initial_torques=guess,
                  start=evaluate(job.scenario, guess, job.bounds))
    return run


def reference_vault_ms(job: Job) -> float:
    """One evaluation of the example vault, ms: the fastest of 5 rounds of 50."""
    import json

    with open(ROOT / "examples" / "example_torques.json", encoding="utf-8") as fh:
        torques = Poly6Torques.from_json_dict(json.load(fh))
    evaluate(job.scenario, torques, job.bounds)
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(50):
            evaluate(job.scenario, torques, job.bounds)
        rounds.append((time.perf_counter() - t0) / 50 * 1e3)
    return min(rounds)


def _source_state() -> dict:
    """The commit measured and whether the optimiser sources differ from it."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                                  check=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None
    digest = hashlib.sha256()
    for path in sorted((ROOT / "mjvault" / "optimize").glob("*.py")):
        digest.update(path.read_bytes())
    return {"commit": git("rev-parse", "HEAD"),
            "modified": git("diff", "--name-only", "HEAD", "--", "mjvault", "optimize"),
            "optimizer_sources_sha256": digest.hexdigest()[:16]}


def _progress(run: Run):
    poly6 = ("" if run.poly6_height_m is None else
             f" (from the poly6 optimum {run.poly6_height_m:.7f} m; free solve "
             f"{run.free_wall_s:.1f} s)")
    if run.pull_wall_s is not None:
        poly6 += f" (pull {run.pull_wall_s:.1f} s)"
    print(f"{run.label}: {run.height_m:.7f} m, feasible {run.feasible}, {run.evaluations} "
          f"evaluations, {run.wall_s:.1f} s{poly6}", file=sys.stderr, flush=True)


def summary(runs: list[Run]) -> dict:
    ok = [r for r in runs if r.feasible]
    heights = [r.height_m for r in ok]
    out = {
        "runs": len(runs),
        "feasible": len(ok),
        "feasible_fraction": len(ok) / len(runs) if runs else math.nan,
        "evaluations_mean": statistics.fmean(r.evaluations for r in runs),
        "wall_s_mean": statistics.fmean(r.wall_s for r in runs),
        "wall_s_max": max(r.wall_s for r in runs),
        "cpu_s_mean": statistics.fmean(r.cpu_s for r in runs),
    }
    if heights:
        mean = statistics.fmean(heights)
        out.update({
            "height_m_mean": mean,
            "height_m_min": min(heights),
            "height_m_max": max(heights),
            "height_m_stdev": statistics.stdev(heights) if len(heights) > 1 else 0.0,
            "spread": (max(heights) - min(heights)) / mean,
        })
        near = [r for r in ok if r.evaluations_to_1pct is not None]
        out["evaluations_to_1pct_mean"] = (
            statistics.fmean(r.evaluations_to_1pct for r in near) if near else math.nan)
        out["wall_to_1pct_s_mean"] = (
            statistics.fmean(r.wall_to_1pct_s for r in near) if near else math.nan)
        poly6 = [r.poly6_height_m for r in ok if r.poly6_height_m is not None]
        if poly6:  # free controls: the poly6 optima they started from, and the gap
            out.update({"poly6_height_m_mean": statistics.fmean(poly6),
                        "poly6_height_m_min": min(poly6), "poly6_height_m_max": max(poly6),
                        "poly6_spread": (max(poly6) - min(poly6)) / statistics.fmean(poly6),
                        "gap_m_mean": mean - statistics.fmean(poly6),
                        "poly6_wall_s_mean": statistics.fmean(
                            r.wall_s - r.free_wall_s for r in ok if r.free_wall_s is not None)})
        pulls = [r.pull_wall_s for r in ok if r.pull_wall_s is not None]
        if pulls:
            out["pull_wall_s_mean"] = statistics.fmean(pulls)
        out["step_converged"] = sum(
            abs(r.step_change_mm) < 1e3 * STEP_CHECK_HEIGHT_M
            and r.ledger_residual_pct <= 100.0 * STEP_CHECK_LEDGER_FRACTION for r in ok)
    return out


def _fmt(v, spec):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—".rjust(int(spec.rstrip("dfs").split(".")[0]))
    return format(v, spec)


def print_table(title, runs):
    print(title)
    print(f"{'run':>10s} {'feas':>5s} {'height m':>9s} {'release s':>9s} {'apex x m':>8s} "
          f"{'evals':>6s} {'wall s':>7s} {'cpu s':>7s} {'evals→1%':>8s} {'wall→1%':>8s} "
          f"{'start m':>8s} {'start g':>7s} {'dt/4 mm':>7s} {'ledger%':>7s}")
    for r in runs:
        print(f"{r.label:>10s} {'yes' if r.feasible else 'NO':>5s} {r.height_m:9.4f} "
              f"{r.release_time_s:9.4f} {r.apex_x_m:8.4f} {r.evaluations:6d} {r.wall_s:7.1f} "
              f"{r.cpu_s:7.1f} {_fmt(r.evaluations_to_1pct, '8d')} "
              f"{_fmt(r.wall_to_1pct_s, '8.1f')} {_fmt(r.start_height_m, '8.3f')} "
              f"{_fmt(r.start_max_violation, '7.3f')} {_fmt(r.step_change_mm, '+7.2f')} "
              f"{_fmt(r.ledger_residual_pct, '7.3f')}")


def summary_line(name, s):
    if "height_m_mean" not in s:
        return f"{name}: feasible {s['feasible']}/{s['runs']}"
    return (f"{name}: feasible {s['feasible']}/{s['runs']}, height {s['height_m_mean']:.4f} m "
            f"(min {s['height_m_min']:.4f}, max {s['height_m_max']:.4f}), spread "
            f"{100 * s['spread']:.2f} %, {s['evaluations_mean']:.0f} evaluations and "
            f"{s['wall_s_mean']:.1f} s wall ({s['cpu_s_mean']:.1f} s CPU) per run, within 1 % "
            f"after {s['evaluations_to_1pct_mean']:.0f} evaluations / "
            f"{s['wall_to_1pct_s_mean']:.1f} s; {s['step_converged']} of {s['feasible']} "
            f"feasible optima converged at their step (1 mm, 0.1 %)"
            + ("" if "poly6_height_m_mean" not in s else
               f"; from poly6 optima of {s['poly6_height_m_mean']:.4f} m (min "
               f"{s['poly6_height_m_min']:.4f}, max {s['poly6_height_m_max']:.4f}, spread "
               f"{100 * s['poly6_spread']:.2f} %, {s['poly6_wall_s_mean']:.1f} s wall without "
               f"the free solve), a gap of {s['gap_m_mean']:.4f} m")
            + ("" if "pull_wall_s_mean" not in s else
               f"; the pull {s['pull_wall_s_mean']:.1f} s of it"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", default=str(ROOT / "optimize" / "benchmark.toml"))
    parser.add_argument("--seeds", type=int, default=10, help="how many seeds (default 10)")
    parser.add_argument("--first-seed", type=int, default=1,
                        help="the first seed (default 1): seeds FIRST..FIRST+N-1")
    parser.add_argument("--guesses", type=int, default=10,
                        help="scaled initial guesses (default 10; 0 skips the test)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--methods", default=None,
                        help="comma-separated optimiser methods to run the seeds with, "
                             "compared against the first (default: the job's own)")
    parser.add_argument("--json", metavar="FILE", help="also write every figure to FILE as JSON")
    args = parser.parse_args()
    job = load_job(args.job).replace_settings(workers=args.workers)
    methods = args.methods.split(",") if args.methods else [job.settings.method]
    settings_of = {}  # method → the job's settings it runs with (seed and workers set per run)
    for m in methods:
        if m.endswith(".toml"):
            other = load_job(m)
            if (other.scenario, other.bounds) != (job.scenario, job.bounds):
                parser.error(f"--methods: {m} has another scenario or other bounds than {args.job}")
            settings_of[m] = other.settings
            continue
        name, _, solver = m.partition(":")
        if name not in METHODS:
            parser.error(f"--methods: unknown method {m!r} (one of {', '.join(METHODS)})")
        if solver and (name != "direct" or solver not in DIRECT_SOLVERS):
            parser.error(f"--methods: unknown solver in {m!r} (direct:"
                         f"{' or direct:'.join(DIRECT_SOLVERS)})")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    load_start = os.getloadavg()
    source = _source_state()  # the code this process has loaded
    speed_start = reference_vault_ms(job)

    by_method, seed1 = {}, None
    for method in methods:
        runs = by_method[method] = []
        if method in settings_of:
            name, changes = settings_of[method].method, dataclasses.asdict(settings_of[method])
            changes.pop("workers")
        else:
            name, _, solver = method.partition(":")
            changes = {"method": name} | ({"direct_solver": solver} if solver else {})
        for seed in seeds:
            tag = f"seed {seed}" if len(methods) == 1 else f"{pathlib.Path(method).stem[:12]} {seed}"
            changes["seed"] = seed
            run, res = _run(tag, job.replace_settings(**changes))
            runs.append(run)
            if seed == seeds[0] and job.replace_settings(**changes) == job.replace_settings(seed=seed):
                seed1 = res
            _progress(run)
    seed_runs = by_method[methods[0]]
    guess_runs = []
    if args.guesses and seed1 is not None:
        base = job.replace_settings(seed=seeds[0])
        for k in range(1, args.guesses + 1):
            guess = scaled_guess(base, seed1.torques, np.random.default_rng(k))
            guess_runs.append(run_from_guess(f"guess {k}", base, guess))
            _progress(guess_runs[-1])
    load_end = os.getloadavg()
    speed_end = reference_vault_ms(job)

    report = {
        "job": str(args.job),
        "job_digest": job.digest(),
        "source": source,
        "workers": args.workers,
        "load_average_start": load_start,
        "load_average_end": load_end,
        "reference_vault_ms_start": speed_start,
        "reference_vault_ms_end": speed_end,
        "pole_force_callback": poleforce.backend(),
        "seeds": [dataclasses.asdict(r) for r in seed_runs],
        "seeds_summary": summary(seed_runs),
        "methods": {m: {"seeds": [dataclasses.asdict(r) for r in runs],
                        "summary": summary(runs)} for m, runs in by_method.items()},
        "guesses": [dataclasses.asdict(r) for r in guess_runs],
        "guesses_summary": summary(guess_runs) if guess_runs else None,
    }
    if args.json:
        from mjvault.io.jsonio import dumps_json

        pathlib.Path(args.json).write_text(dumps_json(report), encoding="utf-8")
    print()
    for method, runs in by_method.items():
        print_table(f"seeds {seeds[0]}..{seeds[-1]} of {args.job}, method {method}, "
                    f"{args.workers} workers", runs)
        print()
    if len(methods) > 1:
        base = by_method[methods[0]]
        for method in methods[1:]:
            print(f"{method} / {methods[0]}, per seed: height ratio, wall ratio")
            for a, b in zip(base, by_method[method]):
                print(f"  seed {a.seed}: {b.height_m / a.height_m:.4f}, {b.wall_s / a.wall_s:.2f}")
        print()
    if guess_runs:
        print()
        print_table(f"seed-{seeds[0]} optimum × U({GUESS_FACTORS[0]}, {GUESS_FACTORS[1]}) per node "
                    f"coordinate, open-loop phases from there", guess_runs)
    print()
    src = report["source"]
    print(f"commit {src['commit']}"
          f"{' (optimiser sources modified, ' + src['optimizer_sources_sha256'] + ')' if src['modified'] else ''}; "
          f"load average {load_start[0]:.2f} at start, {load_end[0]:.2f} at end "
          f"({os.cpu_count()} CPUs); reference vault {speed_start:.2f} ms at start, "
          f"{speed_end:.2f} ms at end ({report['pole_force_callback']} pole-force callback)")
    for method, runs in by_method.items():
        print(summary_line(f"seeds, {method}", summary(runs)))
    if guess_runs:
        print(summary_line("initial guesses", report["guesses_summary"]))


if __name__ == "__main__":
    main()
