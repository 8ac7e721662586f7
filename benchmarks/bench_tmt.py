"""Speed of one benchmark vault: the MuJoCo model against the TMT reference and the thesis style.

Prints, for the benchmark with the example torques: wall time per vault (best and
median of --repeat), steps, pole solutions, time per step, and the height with its
difference from `mjvault.core.sim.simulator` at 1/8 of the step, for

- the MuJoCo model (`mjvault.core.sim.simulator`, RK4 at 5 and 10 ms, pole table at every stage);
- the TMT equations (`mjvault.reference.tmt`, RK4 at 5 and 10 ms, exact elastica at
  every stage);
- the thesis style (TMT, RK4 20 ms, `scipy.optimize.fsolve` at every stage).

    python benchmarks/bench_tmt.py [--torques examples/example_torques.json] [--repeat 10]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time

from mjvault.core.controls import Poly6Torques
from mjvault.core.scenario import BENCHMARK
from mjvault.core.sim.simulator import Simulator
from mjvault.reference import tmt

ROOT = pathlib.Path(__file__).resolve().parents[1]


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, min(times), statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--torques", default=str(ROOT / "examples" / "example_torques.json"))
    parser.add_argument("--repeat", type=int, default=10)
    args = parser.parse_args()
    torques = Poly6Torques.from_json_dict(json.loads(pathlib.Path(args.torques).read_text()))

    Simulator(BENCHMARK).run(torques)  # builds the pole table once
    fine = 0.005 / 8
    reference = Simulator(BENCHMARK.replace(timestep_s=fine)).run(torques)
    runs = []
    for dt in (0.005, 0.01):
        sc = BENCHMARK.replace(timestep_s=dt)
        sim = Simulator(sc)  # its model built once, outside the timing
        sim.run(torques)
        runs += [
            (f"MuJoCo model, RK4 {dt * 1e3:g} ms", dt, lambda sim=sim: sim.run(torques)),
            (f"TMT, RK4 {dt * 1e3:g} ms, elastica", dt, lambda sc=sc: tmt.simulate(sc, torques)),
        ]
    thesis = BENCHMARK.replace(timestep_s=0.02)
    runs.append(("thesis style, RK4 20 ms, fsolve", 0.02,
                 lambda: tmt.simulate(thesis, torques, pole="fsolve")))
    print(f"reference height (mjvault.core.sim.simulator at {fine * 1e3:g} ms): "
          f"{reference.height_m:.5f} m")
    print(f"{'':>32} {'best ms':>8} {'median ms':>10} {'steps':>6} {'us/step':>8} "
          f"{'height m':>10} {'Δh mm':>8}")
    for label, dt, fn in runs:
        out, best, median = timed(fn, args.repeat)
        steps = round(out.release_time_s / dt + 0.5)
        print(f"{label:>32} {best * 1e3:>8.2f} {median * 1e3:>10.2f} {steps:>6d} "
              f"{best / steps * 1e6:>8.1f} {out.height_m:>10.5f} "
              f"{(out.height_m - reference.height_m) * 1e3:>+8.3f}")


if __name__ == "__main__":
    main()
