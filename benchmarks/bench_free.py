"""Free controls against poly6: the direct method in the free-control space from a start.

From TORQUES.json (poly6, the `simulate` format; or a free-control file this script
wrote), solves the benchmark by direct multiple shooting with torques free at knots
every 0.05 s (mjvault.optimize.free), in rounds: each round is one solver run (SLSQP, or
IPOPT with `--solver ipopt`) of at most the given iterations from where the last one
ended, until the solver reports success. The
answer is simulated again by single shooting and judged by the optimiser's
constraints and step check, and its energy ledger printed. The poly6 least-squares fit
of the answer is simulated too (the start of a poly6 solve from it).

    python benchmarks/bench_free.py TORQUES.json [--iterations 800,1500]
        [--interval-steps 20] [--solver slsqp|ipopt] [--out FILE]

`--iterations 0` only simulates and judges TORQUES.json.

docs/notes/direct-method.md reports what it gave.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

from mjvault.core.controls import Poly6Torques
from mjvault.io.jsonio import dumps_json
from mjvault.optimize import direct, free, problem
from mjvault.optimize.job import Job

JOINTS = ("hand", "shoulder", "hip")


def load(path) -> Poly6Torques | free.NodeTorques:
    data = json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    if data.get("basis") == "free":
        return free.NodeTorques(data["step_s"], *(tuple(data["knots"][j]) for j in JOINTS))
    return Poly6Torques.from_json_dict(data)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("torques")
    parser.add_argument("--iterations", default="800,1500",
                        help="solver iterations of each round, comma-separated")
    parser.add_argument("--solver", default="slsqp", choices=("slsqp", "ipopt"))
    parser.add_argument("--interval-steps", type=int, default=20)
    parser.add_argument("--out", help="write the answer (free-control JSON) and figures here")
    args = parser.parse_args()
    job = Job()
    controls = load(args.torques)
    start = problem.vault(job.scenario, controls)
    if not start.pole_released:
        sys.exit(f"bench_free: the start does not complete a vault ({start.stop_reason})")
    print(f"start: {start.height_m:.4f} m, released at {start.release_time_s:.4f} s")
    rounds = []
    for limit in (int(v) for v in args.iterations.split(",")):
        if limit <= 0:
            break  # 0: only simulate and judge the given torques
        # Knots up to the latest release this round's transcription allows.
        release = problem.vault(job.scenario, controls).release_time_s
        space = direct.free_space(job, release, interval_steps=args.interval_steps)
        t0 = time.perf_counter()
        r = direct.solve(job, controls, space=space, interval_steps=args.interval_steps,
                         maxiter=limit, solver=args.solver)
        rounds.append({"iterations": r.solution.jacobians, "height_m": r.vault.height_m,
                       "transcription_height_m": r.height_m, "feasible": r.feasible,
                       "max_violation": r.evaluation.max_violation,
                       "message": r.solution.message, "wall_s": time.perf_counter() - t0})
        print(f"round {len(rounds)}: {r.vault.height_m:.4f} m (transcription "
              f"{r.height_m:.4f}), feasible {r.feasible} ({r.evaluation.max_violation:.1e}), "
              f"{r.solution.jacobians} iterations, {rounds[-1]['wall_s']:.0f} s: "
              f"{r.solution.message}", flush=True)
        controls = r.torques
        if r.solution.success:
            break
    vault = problem.vault(job.scenario, controls)
    check = problem.check_step(job.scenario, controls)
    ledger = vault.ledger
    mass = job.scenario.body_mass_kg
    added = ledger.work_hand_J + ledger.work_shoulder_J + ledger.work_hip_J
    print(f"answer: {vault.height_m:.4f} m; step check {1e3 * check.height_change_m:+.2f} mm, "
          f"ledger {100 * check.residual_fraction:.3f} %; actuators {added:.0f} J "
          f"({added / mass:+.1f} J/kg: hand {ledger.work_hand_J:.0f}, shoulder "
          f"{ledger.work_shoulder_J:.0f}, hip {ledger.work_hip_J:.0f} J)")
    fit = free.poly6_fit(controls)
    fitted = problem.evaluate(job.scenario, fit, job.bounds)
    print(f"poly6 least-squares fit of the answer: {fitted.height_m:.4f} m, largest "
          f"violation {fitted.max_violation:.3g} of a bound")
    if args.out:
        report = {"start": args.torques, "start_height_m": start.height_m, "rounds": rounds,
                  "height_m": vault.height_m, "step_change_m": check.height_change_m,
                  "actuator_work_J": added, "poly6_fit_height_m": fitted.height_m,
                  "poly6_fit_max_violation": fitted.max_violation,
                  "torques": controls.to_json_dict()}
        pathlib.Path(args.out).write_text(dumps_json(report), encoding="utf-8")


if __name__ == "__main__":
    main()
