"""Is there a feasible vault at a sweep point? Free-control direct solves from many starts.

A sweep point (benchmarks/bench_sweep.py) that the optimiser leaves infeasible is
reported as such only with evidence: the free-control direct method
(`mjvault.optimize.exact.solve_free`; knots every 0.05 s hold any poly6 profile to
O(step²), so they can do what poly6 does and more) from many different starts, none of
which ends feasible, and the least violation they reach.

The starts are the node-basis points of docs/notes/data/exact-starts.json (the searches'
vaults of benchmark seeds, each a different basin), in the file's order, those whose
poly6 vault at the point completes (the pole releases; a start that does not vault
gives the method nothing to start from and is skipped and counted), up to --starts per
point. Each is solved under the point's job (optimize/benchmark_free.toml with the
point's scenario changes) within --iterations IPOPT iterations in all (and --seconds,
where given: a wall-clock budget makes the answers depend on the machine's speed).
Where a free-control solve ends feasible, the point's poly6 job is solved from that
answer too (`exact.solve_start` from the least-squares poly6 fit of its knots up to the
release, within the job's own iterations; `--no-poly6`: not): a feasible poly6 vault
there is a feasible result of the point's own job. Results go to --out (JSON, written
atomically after every solve; a run with the same --out, controls and budget resumes
where it stopped).

`--controls poly6` solves the point's poly6 job instead (optimize/benchmark.toml with
the point's changes; `exact.solve_start` from each start, as `mjvault optimize` solves
from its search's vault, within the job's own iterations unless --iterations is
given): the job's own method from many starts rather than from one search.

    python benchmarks/infeasible_starts.py --out FILE [--points NAME,NAME]
        [--controls free|poly6] [--starts 20] [--iterations 600] [--seconds 0]
        [--workers 2] [--no-poly6]

The point "benchmark" (no change) gives the free-control optima from the same starts.

Prints, per point: starts tried, starts that vault, solves feasible, the highest
feasible height, the least violation (largest normalised constraint violation of the
answer by single shooting, `problem.score`) and the start that reached it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_sweep import POINTS

from mjvault.optimize import exact, free, problem
from mjvault.optimize.job import load_job

STARTS_FILE = ROOT / "docs" / "notes" / "data" / "exact-starts.json"
JOB_FILE = ROOT / "optimize" / "benchmark_free.toml"
POLY6_JOB_FILE = ROOT / "optimize" / "benchmark.toml"
JOB_FILES = {"free": JOB_FILE, "poly6": POLY6_JOB_FILE}  # the job of each control space
DEFAULT_POINTS = "stiffness_2772,stiffness_3000,mass_60,mass_65"
CHANGES = {"benchmark": {}} | POINTS


def point_job(name, budget, path=JOB_FILE):
    """The point's job, its direct solves within budget = (iterations, seconds) (None:
    the job's own)."""
    job = load_job(path)
    job = dataclasses.replace(job, scenario=job.scenario.replace(**CHANGES[name]))
    iterations, seconds = budget
    return job.replace_settings(
        direct_iterations=job.settings.direct_iterations if iterations is None
        else int(iterations), direct_seconds=float(seconds))


def poly6_from(job, knots):
    """The poly6 job's direct answer from the least-squares poly6 fit of free-control
    knots up to a knot past their vault's release (the knots after it move nothing)."""
    release = problem.vault(job.scenario, knots).release_time_s
    fit = free.poly6_fit(knots, until_s=release + knots.step_s)
    out = exact.solve_start(job, problem.node_basis(job).from_torques(fit))
    return {"poly6_feasible": bool(out.feasible), "poly6_height_m": float(out.height_m),
            "poly6_max_violation": float(out.max_violation),
            "poly6_converged": bool(out.success), "poly6_message": out.message,
            "poly6_answer": None if out.x is None else [float(v) for v in out.x]}


def start_vault(job, x):
    """The start's poly6 torques and its vault's (released, height, max violation)."""
    torques = problem.node_basis(job).to_torques(np.asarray(x, dtype=float))
    vault = problem.vault(job.scenario, torques)
    ev = problem.score(job.scenario, vault, job.bounds)
    return torques, bool(vault.pole_released), float(ev.height_m), float(ev.max_violation)


def solve(task):
    name, key, x, budget, poly6, controls = task
    job = point_job(name, budget, JOB_FILES[controls])
    torques, released, height, violation = start_vault(job, x)
    rec = {"point": name, "start": key, "controls": controls, "budget": list(budget),
           "start_vaults": released, "start_height_m": height,
           "start_max_violation": violation}
    if not released:
        return rec
    t0 = time.perf_counter()
    if controls == "poly6":
        out, space = exact.solve_start(job, x), None
    else:
        out, space = exact.solve_free(job, torques)
    rec.update({"feasible": bool(out.feasible), "height_m": float(out.height_m),
                "max_violation": float(out.max_violation), "converged": bool(out.success),
                "message": out.message, "iterations": int(out.iterations),
                "stages": len(out.stages), "wall_s": time.perf_counter() - t0,
                "knot_step_s": None if space is None else space.step_s,
                "answer": None if out.x is None else [float(v) for v in out.x]})
    return follow((rec, budget)) if poly6 else rec


def follow(task):
    """A feasible free-control answer's poly6 solve (`poly6_from`), where not yet done."""
    rec, budget = task
    if rec.get("feasible") and rec.get("answer") and "poly6_feasible" not in rec:
        # (the poly6 job's own iteration budget: its stages, as `mjvault optimize` runs them)
        job = point_job(rec["point"], (None, budget[1]), POLY6_JOB_FILE)
        knots = free.FreeSpace(len(rec["answer"]) // 3, rec["knot_step_s"],
                               problem.node_basis(job).scales_Nm).controls(rec["answer"])
        t1 = time.perf_counter()
        rec = rec | poly6_from(job, knots)
        rec["poly6_wall_s"] = time.perf_counter() - t1
    return rec


def write(path, records):
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(records, indent=1), encoding="utf-8")
    os.replace(tmp, path)


def summary(names, records, wanted):
    print("| point | starts tried | vault at the point | solved | feasible | highest feasible m "
          "| least violation (start) | converged | poly6 from a feasible answer | wall s |")
    print("|---" * 10 + "|")
    for name in names:
        rs = [r for r in records if r["point"] == name]
        solved = [r for r in rs if r["start_vaults"]]
        feas = [r for r in solved if r["feasible"]]
        best = min(solved, key=lambda r: r["max_violation"], default=None)
        least = "—" if best is None else f"{best['max_violation']:.4f} ({best['start']})"
        high = f"{max(r['height_m'] for r in feas):.4f}" if feas else "none"
        ran = [r for r in feas if "poly6_feasible" in r]  # (none with --no-poly6)
        p6 = [r for r in ran if r["poly6_feasible"]]
        p6 = (f"{len(p6)} of {len(ran)} feasible, highest "
              f"{max(r['poly6_height_m'] for r in p6):.4f} m" if p6 else
              f"none of {len(ran)} feasible" if ran else "not run" if feas else "—")
        print(f"| {name} | {len(rs)} | {len(solved)} | {len(solved)}/{wanted} | {len(feas)} | "
              f"{high} | {least} | {sum(r['converged'] for r in solved)} | {p6} | "
              f"{sum(r['wall_s'] + r.get('poly6_wall_s', 0) for r in solved):.0f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--points", default=DEFAULT_POINTS)
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--controls", choices=("free", "poly6"), default="free")
    parser.add_argument("--iterations", type=int, default=None,
                        help="IPOPT iterations a start (free: 600; poly6: the job's own)")
    parser.add_argument("--seconds", type=float, default=0.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-poly6", action="store_true",
                        help="no poly6 solve from the feasible free-control answers")
    args = parser.parse_args()
    names = args.points.split(",")
    unknown = [n for n in names if n not in CHANGES]
    if unknown:
        parser.error(f"--points: unknown {', '.join(unknown)} (known: {', '.join(CHANGES)})")
    if args.iterations is None and args.controls == "free":
        args.iterations = 600
    if (args.starts < 1 or (args.iterations is not None and args.iterations < 1)
            or args.workers < 1 or args.seconds < 0):
        parser.error("--starts, --iterations and --workers must be positive, --seconds "
                     "zero (no limit) or more")
    budget = (args.iterations, args.seconds)
    out = pathlib.Path(args.out)
    try:
        records = json.loads(out.read_text(encoding="utf-8")) if out.exists() else []
    except (OSError, ValueError) as exc:
        parser.error(f"--out: cannot read {out}: {exc}")
    # (records without a budget: written before it was recorded, at the budget given)
    # (and without controls: free controls, the only ones before)
    done = {(r["point"], r["start"]) for r in records
            if r.get("budget", list(budget)) == list(budget)
            and r.get("controls", "free") == args.controls}
    starts = json.loads(STARTS_FILE.read_text(encoding="utf-8"))
    followed = [] if args.no_poly6 or args.controls == "poly6" else [r for r in records if r.get("feasible")
                                         and "poly6_feasible" not in r]
    records = [r for r in records if r not in followed]
    # Which starts vault at each point is cheap to know (one simulation each): choose the
    # first --starts that do, so the solves can run in any order.
    tasks = []
    for name in names:
        job = point_job(name, budget, JOB_FILES[args.controls])
        chosen = 0
        for key, x in starts.items():
            if chosen == args.starts:
                break
            vaults = start_vault(job, x)[1]
            chosen += vaults
            if (name, key) in done:
                continue
            if not vaults:
                records.append({"point": name, "start": key, "controls": args.controls,
                                "budget": list(budget), "start_vaults": False})
                continue
            # (a poly6 follow-up only of free-control answers)
            tasks.append((name, key, x, budget,
                          not args.no_poly6 and args.controls == "free", args.controls))
    # Round robin over the points, so that a stopped run has covered each.
    tasks.sort(key=lambda t: ([k for k in starts].index(t[1]), names.index(t[0])))
    write(out, records)
    print(f"{len(tasks)} solves to run, {len(records)} records kept", flush=True)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for rec in pool.imap_unordered(follow, [(r, budget) for r in followed]):
            records.append(rec)
            write(out, records)
        for rec in pool.imap_unordered(solve, tasks):
            records.append(rec)
            write(out, records)
            print(f"{rec['point']:>16s} {rec['start']:>9s} feasible {rec['feasible']!s:5s} "
                  f"{rec['height_m']:.4f} m violation {rec['max_violation']:.4f} "
                  f"converged {rec['converged']!s:5s} {rec['wall_s']:.0f} s" + (
                      f"; poly6 from it: feasible {rec['poly6_feasible']} "
                      f"{rec['poly6_height_m']:.4f} m" if "poly6_feasible" in rec else ""),
                  flush=True)
    summary(names, [r for r in records if r.get("controls", "free") == args.controls],
            args.starts)


if __name__ == "__main__":
    main()
