"""Stand-ins for PX4 SITL multi-vehicle, for `firefleet mission --backend px4` in the tests.

``python -m tests.px4_standin SCENARIO N BASE_PORT AUTOPILOT_PORT`` runs N PX4-like
autopilots (px4_bridge.px4_sim) as SITL would: instance k (0-based) has system id k + 1,
sends to UDP BASE_PORT + k, listens on AUTOPILOT_PORT + k, and its local frame begins where
it was spawned (the scenario's start position of drone k + 1), so that the bridges must add
the origin. It runs until SIGINT or SIGTERM. No ROS: this is the vehicle side.
"""

import signal
import sys
import time

from firefleet.mission_config import team_start
from firefleet.scenario import load_scenario
from px4_bridge.px4_sim import Px4Sim, Px4SimParams, scenario_physics


def main(argv: list[str]) -> int:
    scenario, n = load_scenario(argv[0]), int(argv[1])
    base_port, autopilot_port = int(argv[2]), int(argv[3])
    starts, energies = team_start(scenario, n)
    e, c, charger = scenario.energy, scenario.controller, scenario.charger
    sims = []
    for k in range(n):
        sx, sy = starts[k]
        cx, cy = charger.center_m
        sims.append(Px4Sim(Px4SimParams(
            system_id=k + 1, host='127.0.0.1', port=autopilot_port + k,
            client_port=base_port + k, start_enu_m=(0.0, 0.0, 0.0), start_battery=energies[k],
            pad_enu_m=(cx - sx, cy - sy), seed=k, **scenario_physics(c, e, charger))))
    running = [True]

    def stop(*_):
        running[0] = False
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    while running[0]:
        for sim in sims:
            sim.step()
        time.sleep(0.02)
    for sim in sims:
        sim.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
