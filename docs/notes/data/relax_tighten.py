"""Relax the hand narrowing, then tighten it: the record behind docs/notes/direct-method.md,
"Relaxing the hand narrowing and tightening it again" (the first table).

    python docs/notes/data/relax_tighten.py JOB.toml RUN_DIR K RELAX_NM [SOLVER]

From the K-th polish start (0-based) in RUN_DIR/checkpoint.pkl, an IPOPT direct solve
(20-step intervals, at most 400 iterations) of JOB with the hand bound narrowing to
RELAX_NM at release, then a solve of JOB itself from that answer by SOLVER (ipopt by
default, or slsqp). `direct_relax_hand_Nm` in a job does both, with its own fallbacks
(docs/MODEL.md).
"""
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import numpy as np
from degree_continuation import describe

from mjvault.optimize import direct, problem
from mjvault.optimize.job import load_job

job = load_job(sys.argv[1])
run, k, relax = Path(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
solver = sys.argv[5] if len(sys.argv) > 5 else "ipopt"
with open(run / "checkpoint.pkl", "rb") as fh:
    st = pickle.load(fh)["state"]
torques = problem.node_basis(job).to_torques(np.asarray(st.polish_starts[k], float))
print(f"{run.name} start {k}: {describe(job, torques)[0]}", flush=True)
loose = dataclasses.replace(job, bounds=dataclasses.replace(job.bounds,
                                                            hand_torque_release_Nm=relax))
for stage, j, s in (("relaxed", loose, "ipopt"), ("tightened", job, solver)):
    t0 = time.perf_counter()
    r = direct.solve(j, torques, interval_steps=20, maxiter=400, solver=s)
    print(f"  {stage}: {describe(j, r.torques)[0]} ({r.solution.solver_iterations} iterations, "
          f"{r.solution.message}, {time.perf_counter() - t0:.0f} s)", flush=True)
    torques = r.torques
