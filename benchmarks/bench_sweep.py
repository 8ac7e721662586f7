"""Does the optimiser find a feasible vault off the benchmark? One run per sweep point.

The benchmark job (optimize/benchmark.toml) with one scenario field changed per point:
the ends of the thesis' sensitivity ranges (pole stiffness 2272-2772 N m², pole length
4.22-4.80 m, vaulter mass 60-87 kg, vaulter height 1.68-1.92 m) and a little beyond.
The thesis keeps the take-off energy fixed when the mass changes ("covered by reducing
the velocity"); the benchmark scales it with the mass (57.03 J/kg), so the mass points
are run both ways (`..._fixed_energy`: 4 106.16 J, the benchmark's total). For each
point: feasible or not, height, evaluations, how many tracker seeds the search used
(restarts: a further seed is tried while every screen has lost its vault), and wall
time. Heights are deterministic; wall times depend on the machine's speed.

    python benchmarks/bench_sweep.py [--seed 1] [--points NAME,NAME] [--workers 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

from mjvault.optimize.job import load_job
from mjvault.optimize.search import optimize

ROOT = pathlib.Path(__file__).resolve().parents[1]
BENCHMARK_ENERGY_J = 4106.16  # 57.03 J/kg × 72 kg, the benchmark's take-off energy

# name → scenario fields changed from the benchmark.
POINTS = {
    "stiffness_2000": {"pole_stiffness_Nm2": 2000.0},
    "stiffness_2272": {"pole_stiffness_Nm2": 2272.0},
    "stiffness_2772": {"pole_stiffness_Nm2": 2772.0},
    "stiffness_3000": {"pole_stiffness_Nm2": 3000.0},
    "length_4.22": {"pole_length_m": 4.22},
    "length_4.30": {"pole_length_m": 4.30},
    "length_4.80": {"pole_length_m": 4.80},
    "length_4.90": {"pole_length_m": 4.90},
    "mass_60": {"body_mass_kg": 60.0},
    "mass_65": {"body_mass_kg": 65.0},
    "mass_80": {"body_mass_kg": 80.0},
    "mass_87": {"body_mass_kg": 87.0},
    "mass_60_fixed_energy": {"body_mass_kg": 60.0, "initial_energy_J": BENCHMARK_ENERGY_J},
    "mass_65_fixed_energy": {"body_mass_kg": 65.0, "initial_energy_J": BENCHMARK_ENERGY_J},
    "height_1.68": {"body_height_m": 1.68},
    "height_1.92": {"body_height_m": 1.92},
    "takeoff_15deg": {"takeoff_angle_deg": 15.0},
    "takeoff_21deg": {"takeoff_angle_deg": 21.0},
}


# The ends of the thesis' sensitivity ranges (its mass sweep keeps the energy fixed).
THESIS_RANGE_ENDS = ("stiffness_2272", "stiffness_2772", "length_4.22", "length_4.80",
                     "mass_60_fixed_energy", "height_1.68", "height_1.92")


def run_point(job, changes):
    job = dataclasses.replace(job, scenario=job.scenario.replace(**changes))
    t0 = time.perf_counter()
    res = optimize(job)
    seeds = len({r.start for r in res.history if r.phase in ("seed", "screen")})
    return {
        "feasible": res.feasible,
        "height_m": res.height_m,
        "max_violation": res.max_violation,
        "evaluations": res.evaluations,
        "tracker_seeds": seeds,
        "wall_s": time.perf_counter() - t0,
        # With method = "direct": each direct solve's answer and whether it converged
        # (a point whose solve did not converge is not read as an optimum).
        "direct": [{"height_m": o.height_m, "feasible": o.feasible, "converged": o.success,
                    "iterations": o.iterations, "message": o.message} for o in res.direct],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", default=str(ROOT / "optimize" / "benchmark.toml"))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--points", help="comma-separated names (default: all)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", metavar="FILE", help="also write the figures to FILE as JSON")
    args = parser.parse_args()
    names = list(POINTS) if not args.points else args.points.split(",")
    unknown = [n for n in names if n not in POINTS]
    if unknown:
        parser.error(f"--points: unknown {', '.join(unknown)} (known: {', '.join(POINTS)})")
    job = load_job(args.job).replace_settings(seed=args.seed, workers=args.workers)
    out = {}
    print(f"{'point':>24s} {'feas':>5s} {'height m':>9s} {'max g':>8s} {'evals':>6s} "
          f"{'seeds':>5s} {'wall s':>7s}", flush=True)
    for name in names:
        r = out[name] = run_point(job, POINTS[name])
        solves = "".join(f" direct {d['height_m']:.4f} m "
                         f"{'converged' if d['converged'] else 'NOT converged'}"
                         for d in r["direct"])
        print(f"{name:>24s} {'yes' if r['feasible'] else 'NO':>5s} {r['height_m']:9.4f} "
              f"{r['max_violation']:8.2e} {r['evaluations']:6d} {r['tracker_seeds']:5d} "
              f"{r['wall_s']:7.1f}{solves}", flush=True)
    feasible = sum(r["feasible"] for r in out.values())
    thesis = [r for n, r in out.items() if n in THESIS_RANGE_ENDS]
    print(f"feasible {feasible}/{len(out)}; at the ends of the thesis' ranges "
          f"{sum(r['feasible'] for r in thesis)}/{len(thesis)}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"seed": args.seed, "points": out,
                       "thesis_range_ends": list(THESIS_RANGE_ENDS)}, fh, indent=1)


if __name__ == "__main__":
    main()
