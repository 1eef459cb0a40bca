"""The PX4-flavoured mock vehicle: a pure autopilot core and its MAVLink server.

* ``autopilot.Autopilot``: modes, arming, land detector, failsafes and PX4-like inner loops;
  ``step(dt, state) -> motor commands`` (pure, deterministic).
* ``simulation.SimulatedVehicle``: the autopilot and ``offboard.model.dynamics.Quadrotor``
  stepped together (1 kHz physics, 250 Hz control).
* ``server.VehicleServer`` / ``server.VehicleConfig``: MAVLink 2 over UDP, PX4 on the wire
  (links, time, lifecycle), with ``links`` (sockets, parsing, dispatch), ``commands``,
  ``param_protocol``, ``setpoint_decoding`` (setpoint semantics on the wire), ``telemetry``
  and ``telemetry_schedule``.
"""

from offboard.vehicle.autopilot import Autopilot, Event, LandedState, Result
from offboard.vehicle.modes import NavState
from offboard.vehicle.server import DEFAULT_HOME, VehicleConfig, VehicleServer, serve_forever
from offboard.vehicle.simulation import SimulatedVehicle

__all__ = [
    "Autopilot",
    "Event",
    "LandedState",
    "NavState",
    "Result",
    "SimulatedVehicle",
    "VehicleConfig",
    "VehicleServer",
    "serve_forever",
    "DEFAULT_HOME",
]
