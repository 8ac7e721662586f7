"""A poly6 vault from a free-control one, by continuation (`exact.solve_pulled`).

A least-squares poly6 fit of a free-control optimum is no vault near it; this pulls the
free controls into the poly6 subspace step by step instead: free-control solves of the
point's free job (optimize/benchmark_free.toml with the point's changes, as
benchmarks/infeasible_starts.py) with the knots' distance from the poly6 profiles
bounded by a shrinking fraction of the start's, each from the answer before, then the
point's poly6 job (optimize/benchmark.toml with its changes) solved by the exact method
from the last answer (`exact.poly6_from_free`: its fit with its states; --from-fit:
grid rounds from the fit's own vault instead, --two-phase: the two-phase stages first,
as from a search start). Writes --out (JSON, atomically): the path (distance
allowed and reached, height, feasible, least violation and knots a step) and the poly6
answer (its node-basis point, height, feasibility, violation).

    python benchmarks/free_to_poly6.py POINT --torques FREE-TORQUES.json --out FILE
        [--iterations 5000] [--factors 0.1,0.01] [--rounds 1] [--threads 1]
        [--from-fit | --two-phase]

POINT: a point of benchmarks/bench_sweep.py or "benchmark"; FREE-TORQUES.json: free
knots (basis "free"), e.g. docs/notes/data/mass65-free-torques.json.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from infeasible_starts import CHANGES, POLY6_JOB_FILE, point_job, write

from mjvault.optimize import exact, free


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("point")
    parser.add_argument("--torques", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--iterations", type=int, default=5000,
                        help="IPOPT iterations of the free solves in all")
    parser.add_argument("--factors", default=",".join(str(f) for f in exact.PULL_FACTORS))
    parser.add_argument("--threads", type=int, default=1,
                        help="threads CasADi evaluates a transcription's steps on")
    parser.add_argument("--rounds", type=int, default=exact.PULL_ROUNDS,
                        help="grid rounds of each factor's free solve, at most")
    parser.add_argument("--from-fit", action="store_true",
                        help="the poly6 solve from the fit's own vault")
    parser.add_argument("--two-phase", action="store_true",
                        help="the poly6 solve from the fit, its two-phase stages first")
    args = parser.parse_args()
    if args.point not in CHANGES:
        parser.error(f"point: unknown {args.point} (known: {', '.join(CHANGES)})")
    try:
        factors = tuple(float(f) for f in args.factors.split(","))
    except ValueError:
        parser.error(f"--factors: not numbers: {args.factors}")
    if not factors or any(not 0.0 <= f for f in factors) or args.iterations < 1 \
            or args.threads < 1 or args.rounds < 1:
        parser.error("--factors must be zero or more, --iterations, --rounds and --threads "
                     "positive")
    try:
        knots = free.NodeTorques.from_json_dict(
            json.loads(pathlib.Path(args.torques).read_text(encoding="utf-8")))
    except (OSError, ValueError) as exc:
        parser.error(f"--torques: {exc}")
    job = point_job(args.point, (args.iterations, 0.0))
    poly6_job = point_job(args.point, (None, 0.0), POLY6_JOB_FILE)
    t0 = time.perf_counter()
    two_phase = True if args.two_phase else (False if args.from_fit else None)
    out, path = exact.solve_pulled(job, knots, poly6_job, factors=factors, rounds=args.rounds,
                                   threads=args.threads, two_phase=two_phase)
    for step in path:
        print(f"distance ≤ {step['allowed']:.4f} (reached {step['distance']:.4f}): "
              f"{step['height_m']:.4f} m feasible {step['feasible']} "
              f"violation {step['max_violation']:.4f}", flush=True)
    print(f"poly6: {out.height_m:.4f} m feasible {out.feasible} violation "
          f"{out.max_violation:.4f} ({out.message}), {time.perf_counter() - t0:.0f} s")
    write(pathlib.Path(args.out), {
        "point": args.point, "torques": args.torques, "factors": list(factors),
        "iterations": args.iterations, "rounds": args.rounds, "two_phase": two_phase,
        "path": path,
        "poly6": {"feasible": bool(out.feasible), "height_m": float(out.height_m),
                  "max_violation": float(out.max_violation), "converged": bool(out.success),
                  "message": out.message,
                  "answer": None if out.x is None else [float(v) for v in out.x]},
        "wall_s": time.perf_counter() - t0})


if __name__ == "__main__":
    main()
