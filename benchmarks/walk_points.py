"""A sweep point's optimum by continuation: the exact direct method (poly6) from the
answer of the point before it, point by point from the benchmark's optimum.

The searches' start is a vault of the point's own search; where that search finds only
low or infeasible vaults, the optimum of a neighbouring point is a better start (the
sweeps' warm starts, `mjvault sweep`, do this with the whole optimiser). Here only the
direct method moves: `exact.solve_start` on the benchmark job (optimize/benchmark.toml)
with one scenario field set to each value in turn, from the previous answer (or, where
that did not vault, the previous start).

    python benchmarks/walk_points.py FIELD V1,V2,... --start TORQUES.json --out FILE
        [--threads 1]

FIELD: a scenario field (body_mass_kg, pole_stiffness_Nm2, ...); TORQUES.json: poly6
torques (a run's torques.json, e.g. the benchmark's). Writes every answer (its
node-basis point too) to FILE (JSON, atomically, after each point; the same command
resumes) and prints height, feasibility, least violation and the solve's verdict.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import time

from mjvault.core.controls import Poly6Torques
from mjvault.optimize import exact, problem
from mjvault.optimize.job import load_job

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("field")
    parser.add_argument("values")
    parser.add_argument("--start", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--job", default=str(ROOT / "optimize" / "benchmark.toml"))
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    base = load_job(args.job)
    if not hasattr(base.scenario, args.field):
        parser.error(f"field: the scenario has no field {args.field!r}")
    try:
        values = [float(v) for v in args.values.split(",")]
        torques = Poly6Torques.from_json_dict(json.loads(pathlib.Path(args.start).read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        parser.error(f"values/--start: {exc}")
    out = pathlib.Path(args.out)
    records = json.loads(out.read_text()) if out.exists() else []
    x = list(problem.node_basis(base).from_torques(torques))
    for rec in records:
        x = rec["answer"] if rec["answer"] is not None else x
    for value in values[len(records):]:
        job = dataclasses.replace(base, scenario=base.scenario.replace(**{args.field: value}))
        t0 = time.perf_counter()
        o = exact.solve_start(job, x, threads=args.threads)
        rec = {"field": args.field, "value": value, "height_m": float(o.height_m),
               "feasible": bool(o.feasible), "max_violation": float(o.max_violation),
               "converged": bool(o.success), "message": o.message,
               "iterations": int(o.iterations), "wall_s": time.perf_counter() - t0,
               "stages": [[s.name, s.iterations, s.height_m, s.feasible] for s in o.stages],
               "answer": None if o.x is None else [float(v) for v in o.x]}
        records.append(rec)
        tmp = out.with_suffix(out.suffix + ".tmp")
        tmp.write_text(json.dumps(records, indent=1))
        os.replace(tmp, out)
        print(f"{args.field} {value:g}: {rec['height_m']:.4f} m feasible {rec['feasible']} "
              f"violation {rec['max_violation']:.3g} {rec['message']} "
              f"{rec['iterations']} its {rec['wall_s']:.0f} s", flush=True)
        if o.x is not None:
            x = rec["answer"]


if __name__ == "__main__":
    main()
