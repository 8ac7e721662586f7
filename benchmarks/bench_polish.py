"""Where the polish lands: each polish start of seeds 1..N polished on its own.

For each seed, the benchmark job's search runs up to its polish (the tracker seed and
the open-loop CMA-ES, exactly as `mjvault optimize` runs them). The first `--starts`
polish starts of that run, in the order the optimiser takes them (its best feasible
vault, then the highest distinct near-feasible ones), are then each polished the way
one of the optimiser's starts is (SLSQP rounds with restoration, at most
`slsqp_evaluations` vaults, one start per worker), and each result is step-checked.

Printed, for k polish starts: the result the optimiser would give with
`polish_starts = k` (the highest vault found, the best CMA-ES vault included, whose
height moves by less than 1 mm at a quarter of the step, as the optimiser chooses),
its mean, min, max and spread over the seeds; then how many of all the polished
starts land within 1 %, 2 % and 5 % of the highest vault any of them reached, and
from that fraction p the number of starts per seed with which all N seeds would land
there with probability 0.9, (1 − (1 − p)^n)^N ≥ 0.9. The k = 4 row is the benchmark
(`bench_optimize.py`), the k = 16 row the job optimize/benchmark_polish16.toml.

This measures the optimiser's polish stage in isolation, through its public parts:
`optimize` without the polish (which reports the starts it would have taken), then
`mjvault.optimize.polish` for each start and for the choice; the figures are
deterministic.

    python benchmarks/bench_polish.py [--seeds 10] [--starts 16] [--workers 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import pathlib
import time

import numpy as np

from mjvault.optimize import polish, problem
from mjvault.optimize.job import load_job
from mjvault.optimize.search import optimize

ROOT = pathlib.Path(__file__).resolve().parent.parent
KS = (1, 2, 4, 6, 8, 12, 16)
_JOB = None


def _height_change(job, x) -> float:
    torques = problem.node_basis(job).to_torques(x)
    return problem.check_step(job.scenario, torques).height_change_m


def _polish(task):
    job, i, x0, samples = task
    t0 = time.perf_counter()
    p = polish.polish_start(job, x0, samples)
    return {"seed": job.settings.seed, "start": i,
            "height_m": p.height_m if p.x is not None else None,
            "height_change_m": _height_change(job, p.x) if p.x is not None else None,
            "vaults": p.evaluations, "wall_s": time.perf_counter() - t0,
            "x": None if p.x is None else [float(v) for v in p.x]}


def polish_starts(job, n_starts: int):
    """(the best CMA-ES vault as (height, x), the polish tasks) of job's search."""
    # The search up to its polish: with polish_starts = n_starts it reports the first
    # n_starts starts it takes (the rest of the search does not depend on the number).
    unpolished = optimize(job.replace_settings(slsqp_iterations=0, polish_starts=n_starts))
    starts = unpolished.polish_starts
    first = problem.evaluate(job.scenario, problem.to_controls(job, starts[0]), job.bounds)
    samples = polish.path_samples(job.scenario, first)
    # Feasible: the first start is the best feasible CMA-ES vault, and the result.
    cmaes = (unpolished.height_m, starts[0]) if unpolished.feasible else None
    return cmaes, [(job, i, x, samples) for i, x in enumerate(starts)]


def main():
    global _JOB
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", default=str(ROOT / "optimize" / "benchmark_single_shooting.toml"))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--starts", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", metavar="FILE", help="also write every start's result to FILE")
    args = parser.parse_args()
    _JOB = load_job(args.job).replace_settings(workers=args.workers)
    seeds = list(range(1, args.seeds + 1))
    cmaes, results = {}, []
    ctx = multiprocessing.get_context("fork")
    for seed in seeds:
        cmaes[seed], tasks = polish_starts(_JOB.replace_settings(seed=seed), args.starts)
        with ctx.Pool(args.workers) as pool:
            done = sorted(pool.map(_polish, tasks, chunksize=1), key=lambda r: r["start"])
        results += done
        print(f"seed {seed:2d}: " + " ".join(
            f"{r['height_m']:.3f}" if r["height_m"] is not None else "none" for r in done),
            flush=True)
    print(f"{'starts':>6s} {'mean m':>7s} {'min m':>7s} {'max m':>7s} {'spread':>7s}")
    for k in (k for k in KS if k <= args.starts):
        hs = []
        for seed in seeds:
            found = [(r["height_m"], np.array(r["x"])) for r in results
                     if r["seed"] == seed and r["start"] < k and r["x"] is not None]
            found += [cmaes[seed]] if cmaes[seed] else []
            # The optimiser's own choice: the highest vault converged at the step.
            hs.append(polish.converged_best(found, lambda x: _height_change(_JOB, x))[0][0]
                      if found else math.nan)
        hs = np.array(hs)
        print(f"{k:6d} {hs.mean():7.4f} {hs.min():7.4f} {hs.max():7.4f} "
              f"{100 * (hs.max() - hs.min()) / hs.mean():6.2f}%")
    heights = [r["height_m"] for r in results if r["height_m"] is not None
               and abs(r["height_change_m"]) < problem.STEP_CHECK_HEIGHT_M]
    top = max(heights)
    print(f"{len(results)} starts polished, {len(heights)} to a converged vault; "
          f"the highest {top:.4f} m; {np.mean([r['wall_s'] for r in results]):.1f} s "
          f"and {np.mean([r['vaults'] for r in results]):.0f} vaults per start")
    for frac in (0.01, 0.02, 0.05):
        hits = sum(h >= (1 - frac) * top for h in heights)
        p = hits / len(results)
        need = (math.log(1 - 0.9 ** (1 / len(seeds))) / math.log(1 - p)) if 0 < p < 1 else math.nan
        print(f"within {100 * frac:.0f} % of it: {hits} of {len(results)} starts (p = {p:.4f}); "
              f"all {len(seeds)} seeds there with probability 0.9 needs {need:.0f} starts per seed")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"job": args.job, "starts": results,
                       "cmaes_height_m": {str(k): v and v[0] for k, v in cmaes.items()}},
                      fh, indent=1)


if __name__ == "__main__":
    main()
