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

from typing import TYPE_CHECKING

from offboard.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from offboard.vehicle.autopilot import Autopilot, Event, LandedState, Result
    from offboard.vehicle.modes import NavState
    from offboard.vehicle.server import DEFAULT_HOME, VehicleConfig, VehicleServer, serve_forever
    from offboard.vehicle.simulation import SimulatedVehicle

_EXPORTS = {
    "Autopilot": "offboard.vehicle.autopilot",
    "Event": "offboard.vehicle.autopilot",
    "LandedState": "offboard.vehicle.autopilot",
    "Result": "offboard.vehicle.autopilot",
    "NavState": "offboard.vehicle.modes",
    "DEFAULT_HOME": "offboard.vehicle.server",
    "VehicleConfig": "offboard.vehicle.server",
    "VehicleServer": "offboard.vehicle.server",
    "serve_forever": "offboard.vehicle.server",
    "SimulatedVehicle": "offboard.vehicle.simulation",
}
__getattr__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "Autopilot",
    "Event",
    "LandedState",
    "Result",
    "NavState",
    "DEFAULT_HOME",
    "VehicleConfig",
    "VehicleServer",
    "serve_forever",
    "SimulatedVehicle",
]
