"""Step-listener example: NLK steers one ego in your own libsumo (or TraCI) script.

Run it with ``python -m nlk.plugin.sumo.example``; the README quotes :func:`main`.
"""

import libsumo as sumo  # or: import traci as sumo

from nlk.networks import test_highway_files
from nlk.plugin.sumo import NLKController


def main(seconds: float = 60.0) -> list:
    cfg = str(test_highway_files()["config"])
    sumo.start(["sumo", "-c", cfg, "--no-step-log"])
    try:
        sumo.vehicle.add("ego", "highway", typeID="ego75", departSpeed="max")
        nlk = NLKController(sumo, egos={"ego": "aggressive"}, seed=1)
        listener = sumo.addStepListener(nlk)  # nlk.step() returns True: it stays registered
        while sumo.simulation.getTime() < seconds:
            sumo.simulationStep()
        offset = sumo.vehicle.getLateralLanePosition("ego")
        sumo.removeStepListener(listener)
        return [nlk.egos, offset]
    finally:
        sumo.close()


if __name__ == "__main__":
    print(main())
