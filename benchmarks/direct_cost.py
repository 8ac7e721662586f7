"""Where a direct run's time goes: its phases, each start's stages and their rounds.

    python benchmarks/direct_cost.py RUN_DIR [RUN_DIR ...]

Reads each run directory's result.json and history.csv (`mjvault optimize` with
method = "direct") and prints, per run: its wall time, the part outside the direct
phase (the search, the choice and its step check) and the direct phase's own; then, summed over the run's starts,
each stage's iterations and seconds (relaxed, tightened, tightened by slsqp; "solve"
where nothing is relaxed), and of the rounds (transcriptions, `direct.solve`) the
iterations spent in rounds after a stage's first whose answer was not the one the stage
kept. The starts run one per worker, so the stages' seconds are worker-seconds and sum
to more than the direct phase's wall time on several workers. Then the same over all
runs, and each stage's seconds per iteration.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

STAGES = ("solve", "relaxed", "tightened", "tightened by slsqp")


def direct_wall(history: list[dict]) -> float:
    """The direct phase's wall seconds from history.csv: each run of "direct" rows ends
    that long after the row before it (one run of them per search)."""
    total, before = 0.0, None
    for i, row in enumerate(history):
        if row["phase"] == "direct":
            if before is None:
                before = float(history[i - 1]["wall_s"]) if i else 0.0
            last = float(row["wall_s"])
            if i + 1 == len(history) or history[i + 1]["phase"] != "direct":
                total += last - before
                before = None
    return total


def tally() -> defaultdict:
    """Per stage name: solves, iterations, seconds, iterations in rounds after the first
    and in those whose answer was not kept."""
    return defaultdict(lambda: {"starts": 0, "iterations": 0, "wall_s": 0.0, "not_kept": 0,
                                "later_rounds": 0})


def costs(record: dict) -> dict:
    """A run's `tally` over its direct solves' stages."""
    out = tally()
    for solve in record.get("direct") or []:
        for stage in solve.get("stages", []):
            c = out[stage["name"]]
            c["starts"] += 1
            c["iterations"] += stage["iterations"]
            c["wall_s"] += stage["wall_s"]
            for k, rd in enumerate(stage["rounds"]):
                if k > 0:
                    c["later_rounds"] += rd["iterations"]
                    if k != stage["kept"]:
                        c["not_kept"] += rd["iterations"]
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    args = parser.parse_args()
    names = list(STAGES)
    print("| run | wall s | other s | direct s | "
          + " | ".join(f"{n}: its, s" for n in names) + " | later rounds: its (not kept) |")
    print("|---" * (5 + len(names)) + "|")
    total = tally()
    walls = []
    for run in args.runs:
        run = Path(run)
        record = json.loads((run / "result.json").read_text(encoding="utf-8"))
        with open(run / "history.csv", encoding="utf-8", newline="") as fh:
            history = list(csv.DictReader(fh))
        wall, direct = float(record["wall_s"]), direct_wall(history)
        walls.append((wall, direct))
        c = costs(record)
        later = sum(v["later_rounds"] for v in c.values())
        not_kept = sum(v["not_kept"] for v in c.values())
        cells = []
        for n in names:
            if n in c:
                cells.append(f"{c[n]['iterations']}, {c[n]['wall_s']:.0f}")
                for key in total[n]:
                    total[n][key] += c[n][key]
            else:
                cells.append("—")
        print(f"| {run} | {wall:.0f} | {wall - direct:.0f} | {direct:.0f} | "
              + " | ".join(cells) + f" | {later} ({not_kept}) |")
    wall = sum(w for w, _ in walls)
    direct = sum(d for _, d in walls)
    print(f"\n{len(walls)} runs: {wall:.0f} s in all, {wall - direct:.0f} s outside the direct "
          f"phase ({(wall - direct) / wall:.0%}), {direct:.0f} s in it")
    stage_s = sum(v["wall_s"] for v in total.values())
    for n in names:
        if n not in total:
            continue
        v = total[n]
        print(f"  {n}: {v['starts']} solves, {v['iterations']} iterations "
              f"({v['iterations'] / v['starts']:.0f} a solve), {v['wall_s']:.0f} worker-s "
              f"({v['wall_s'] / stage_s:.0%} of the stages'), "
              f"{v['wall_s'] / max(v['iterations'], 1):.2f} s an iteration; rounds after the "
              f"first {v['later_rounds']} iterations, of them {v['not_kept']} in rounds "
              f"whose answer was not kept")


if __name__ == "__main__":
    main()
