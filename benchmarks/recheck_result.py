"""Every bound of optimisation results re-checked from their trajectory.csv alone.

    python benchmarks/recheck_result.py RUN_DIR [RUN_DIR ...]

For each run directory (`mjvault optimize ... --out RUN_DIR`) reads result.json (the
job's bounds, the scenario's pole and release, the stop reason and apex) and
trajectory.csv, evaluates the optimiser's constraints from the trajectory's columns
(`constraints.evaluate`, as the optimiser does from the simulated vault) and prints
whether they equal result.json's `constraints`, the largest violation and the binding
constraint. Exits 1 where any run differs.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from mjvault.optimize import constraints
from mjvault.optimize.constraints import Bounds

# Constraint values written to result.json and evaluated again agree to rounding.
RTOL = 1e-12


def recheck(run: Path, result: dict) -> bool:
    with open(run / "trajectory.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    tr = {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}
    g = constraints.evaluate(
        tr, pole_length_m=result["scenario"]["pole_length_m"],
        released=result["stop_reason"] in ("released", "fell_back"),
        apex_x_m=result["apex_x_m"],
        release_chord_fraction=result["scenario"]["release_chord_fraction"],
        bounds=Bounds(**result["job"]["bounds"]))
    written = result["constraints"]
    same = set(g) == set(written) and all(
        abs(g[k] - written[k]) <= RTOL * max(1.0, abs(g[k])) for k in g)
    worst = max(g, key=g.get)
    print(f"{run}: {'the same as result.json' if same else 'DIFFERENT from result.json'}; "
          f"feasible {constraints.feasible(g)}, largest violation "
          f"{constraints.max_violation(g):.3g} ({worst})")
    return same


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    missing = [a for a in argv if not (Path(a) / "result.json").is_file()
               or not (Path(a) / "trajectory.csv").is_file()]
    if missing:
        print(f"run directory {missing[0]}: no result.json and trajectory.csv there",
              file=sys.stderr)
        return 2
    results = {a: json.loads((Path(a) / "result.json").read_text(encoding="utf-8"))
               for a in argv}
    for a, result in results.items():
        if not isinstance(result.get("job"), dict) or "bounds" not in result["job"] \
                or "constraints" not in result:
            print(f"run directory {a}: result.json has no job bounds and constraints "
                  "(not an `mjvault optimize` run)", file=sys.stderr)
            return 2
    # every run printed, not only the first that differs
    same = [recheck(Path(a), result) for a, result in results.items()]
    return 0 if all(same) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
