"""One evaluation of the optimisation problem: a vault → objective and constraints."""

from __future__ import annotations

import dataclasses

from mjvault.optimize import constraints
from mjvault.scenario import Scenario
from mjvault.simulate import Controls, simulate


@dataclasses.dataclass(frozen=True)
class Evaluation:
    height_m: float
    g: dict[str, float]
    stop_reason: str
    release_time_s: float
    apex_x_m: float

    @property
    def max_violation(self) -> float:
        return constraints.max_violation(self.g)

    @property
    def feasible(self) -> bool:
        return constraints.feasible(self.g)


def evaluate(scenario: Scenario, controls: Controls,
             bounds: constraints.Bounds = constraints.Bounds()) -> Evaluation:
    """Simulate and score one vault (objective: height, DESIGN §5.5; constraints §6)."""
    res = simulate(scenario, controls)
    g = constraints.evaluate(
        res.trajectory,
        pole_length_m=scenario.pole_length_m,
        released=res.complete,
        apex_x_m=res.apex_x_m,
        release_chord_fraction=scenario.release_chord_fraction,
        bounds=bounds,
    )
    return Evaluation(res.height_m, g, res.stop_reason, res.release_time_s, res.apex_x_m)
