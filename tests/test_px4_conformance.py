"""Conformance: MAVSDK, a MAVLink implementation we did not write, flies the PX4-like simulator.

MAVSDK expects PX4's behaviour (SPEC §5); if it finds a PX4 autopilot, arms it, starts
offboard and moves it with a velocity setpoint, the simulator behaves like PX4 to a client
other than our bridge; and if its parameter client reads and sets the autopilot's parameters,
the simulator speaks the parameter protocol as PX4 does. MAVSDK listens on 127.0.0.1 only.
"""

import threading
import time

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.param import Param

from px4_bridge.mavlink_link import free_udp_ports
from px4_bridge.px4_protocol import MainMode
from px4_bridge.px4_sim import Px4Sim, Px4SimParams


@pytest.fixture
def px4():
    sim_port, port = free_udp_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=port))
    stop = threading.Event()

    def autopilot():
        while not stop.is_set():
            sim.step()
            time.sleep(0.02)
    thread = threading.Thread(target=autopilot, daemon=True)
    thread.start()
    yield sim, port
    stop.set()
    thread.join(timeout=5)
    sim.close()


def test_mavsdk_finds_a_px4_arms_it_starts_offboard_and_moves_it(px4):
    sim, port = px4
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    assert drone.add_any_connection(f'udpin://127.0.0.1:{port}') == 0      # SUCCESS
    system = drone.first_autopilot(timeout_s=10.0)
    assert system is not None, 'MAVSDK found no autopilot'
    assert system.autopilot_type() == Autopilot.PX4
    action, offboard = Action(system), Offboard(system)
    offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    action.arm()                                      # raises ActionError if refused
    offboard.start()                                  # raises OffboardError if refused
    assert sim.armed and sim.in_mode(MainMode.OFFBOARD)
    start = sim.true_position_enu
    offboard.set_velocity_ned(VelocityNedYaw(0.5, 0.0, -0.5, 0.0))   # north and up
    time.sleep(2.0)
    moved = sim.true_position_enu - start
    assert moved[1] > 0.5 and abs(moved[0]) < 0.2 and moved[2] > 0.5, moved   # ENU
    offboard.stop()


def test_mavsdk_reads_and_sets_its_parameters_as_it_would_px4s(px4):
    """MAVSDK's parameter client decodes a PX4 integer bytewise: if the simulator packed
    COM_OBL_RC_ACT any other way, MAVSDK would read a number other than 5."""
    sim, port = px4
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    assert drone.add_any_connection(f'udpin://127.0.0.1:{port}') == 0
    system = drone.first_autopilot(timeout_s=10.0)
    assert system is not None, 'MAVSDK found no autopilot'
    param = Param(system)
    assert param.get_param_int('COM_OBL_RC_ACT') == 5                 # Hold
    assert param.get_param_float('COM_OF_LOSS_T') == pytest.approx(1.0)
    param.set_param_float('COM_OF_LOSS_T', 0.5)       # raises ParamError if not confirmed
    assert sim.offboard_loss_s == pytest.approx(0.5)
    names = {p.name for p in param.get_all_params().float_params} | \
        {p.name for p in param.get_all_params().int_params}
    assert {'COM_OF_LOSS_T', 'COM_OBL_RC_ACT'} <= names
