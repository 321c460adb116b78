"""The planar object exchange from Python, stopped by your own rule.

Gripper A holds the object with tips 1, 2; gripper B's tips 3, 4 touch it and slide towards
force closure (the residual tasks drive eps_f, eps_m to zero). Instead of running the whole
4.5 s scenario, a stopping rule ends the run as soon as all four contacts are active and the
force-closure residual eps_f is below a threshold. The rule sees each tick's record row
(the fields of the run record: t, q, force, eps_f, eps_m, contact_active, ...).

Run: python examples/planar_exchange.py
"""

from __future__ import annotations

from typing import Any

import numpy as np

import wbqp
from wbqp.summary import format_summary, summarize


def main(eps_f_threshold: float = 0.05, solver: str = "hqp") -> wbqp.Record:
    """Run the exchange until force closure is near; return the record."""
    scenario = wbqp.load_scenario("object_exchange")  # or a path to your own .toml
    controller = wbqp.Controller.from_scenario(scenario, solver=solver)
    plant = wbqp.plants.KinematicPlant(scenario)  # the ideal plant: joints follow exactly

    def near_force_closure(row: dict[str, Any]) -> bool:
        return bool(np.all(row["contact_active"])) and float(row["eps_f"]) < eps_f_threshold

    record = wbqp.simulate(
        scenario,
        controller,
        plant,
        duration=scenario.duration,  # an upper bound: the rule stops it earlier
        progress=False,
        stop_when=near_force_closure,
    )
    print(f"stopped at t = {record.meta['stopped_at']:.3f} s of {scenario.duration} s:")
    eps_f, eps_m = record["eps_f"][-1], record["eps_m"][-1]
    print(f"  eps_f = {eps_f:.3g} < {eps_f_threshold}, eps_m = {eps_m:.3g} m^2")
    print(f"  events: {', '.join(f'{what} at {t:.3f} s' for t, what in record.meta['events'])}")
    print()
    print(format_summary(summarize(record), f"{scenario.name}: {solver}, stopped early"))
    return record


if __name__ == "__main__":
    main()
