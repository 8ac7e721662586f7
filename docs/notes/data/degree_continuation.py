"""Degree continuation: the record behind docs/notes/direct-method.md, "Formulations
with fewer basins".

    python docs/notes/data/degree_continuation.py JOB.toml RUN_DIR K 2,3,4,5,6

From the K-th polish start (0-based) in RUN_DIR/checkpoint.pkl (a finished `mjvault
optimize` run), IPOPT direct solves (20-step intervals, at most 400 iterations) with
the torques restricted to polynomials of each degree d in turn (the coefficients above
d held at zero; coordinates the torques over their bounds at d + 1 Chebyshev nodes;
the start projected by least squares over its vault), each from the answer before;
degree 6 is the job's own poly6 space. One line a stage.
"""
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from mjvault.core.controls import Poly6Torques
from mjvault.optimize import direct, problem
from mjvault.optimize.basis import NodeBasis, chebyshev_nodes
from mjvault.optimize.job import load_job
from mjvault.sweep.strategy import classify

JOINTS = ("hand", "shoulder", "hip")


@dataclasses.dataclass(frozen=True)
class DegreeSpace:
    """Torques of degree `degree` (≤ 5), as poly6 with the higher coefficients zero."""

    basis: NodeBasis
    degree: int
    fit_s: float  # the least-squares projection of a start spans [0, this]

    @property
    def dim(self):
        return 3 * (self.degree + 1)

    def controls(self, u):
        u = np.asarray(u, float).reshape(3, self.degree + 1)
        v = np.vander(chebyshev_nodes(self.basis.duration_s, self.degree + 1), self.degree + 1)
        rows = []
        for i in range(3):
            c = np.linalg.solve(v, u[i] * self.basis.scales_Nm[i])
            rows.append(tuple([0.0] * (6 - self.degree) + [float(x) for x in c]))
        return Poly6Torques(*rows)

    def coordinates(self, torques):
        t = np.linspace(0.0, self.fit_s, 400)
        nodes = chebyshev_nodes(self.basis.duration_s, self.degree + 1)
        return np.concatenate([
            np.polyval(np.polyfit(t, np.polyval(getattr(torques, j), t), self.degree), nodes) / s
            for j, s in zip(JOINTS, self.basis.scales_Nm)])


def describe(job, torques):
    r = problem.vault(job.scenario, torques)
    e = problem.score(job.scenario, r, job.bounds)
    c = classify(r.trajectory, job.bounds.shoulder_power_W)
    state = "feasible" if e.feasible else f"infeasible {e.max_violation:.3g}"
    return (f"{r.height_m:.6f} m {state} {c.strategy} legs {c.legs_elevation_deg:5.1f} deg "
            f"hip {c.hip_flexion_rad:+.2f} rad release {r.release_time_s:.3f} s"), r


def main():
    job = load_job(sys.argv[1])
    run, k = Path(sys.argv[2]), int(sys.argv[3])
    degrees = [int(d) for d in sys.argv[4].split(",")]
    with open(run / "checkpoint.pkl", "rb") as fh:
        st = pickle.load(fh)["state"]
    basis = problem.node_basis(job)
    torques = basis.to_torques(np.asarray(st.polish_starts[k], float))
    line, r = describe(job, torques)
    print(f"{run.name} start {k}: {line}", flush=True)
    for d in degrees:
        space = direct.Poly6Space(basis) if d == 6 else DegreeSpace(basis, d, r.release_time_s)
        t0 = time.perf_counter()
        res = direct.solve(job, torques, space=space, interval_steps=20, maxiter=400,
                           solver="ipopt")
        torques = res.torques
        line, r = describe(job, torques)
        print(f"  degree {d}: {line} ({res.solution.solver_iterations} iterations, "
              f"{res.solution.message}, {time.perf_counter() - t0:.0f} s)", flush=True)
        if not r.pole_released:
            return


if __name__ == "__main__":
    main()
