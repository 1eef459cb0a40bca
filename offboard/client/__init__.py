"""The offboard client: a pure core (phases, vehicle status, safety monitors, the sample scheduler)
and the asyncio shell that flies a mission over a MAVLink link (``OffboardClient``)."""

from typing import TYPE_CHECKING

from offboard.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from offboard.client.runner import ClientOptions, FlightResult, OffboardClient
    from offboard.client.safety import LyapunovGrowthMonitor, SafetyLimits, SafetyMonitor
    from offboard.client.scheduling import SampleScheduler, TelemetryRate
    from offboard.client.status import EstimateSettled, Phase, VehicleStatus

_EXPORTS = {
    "ClientOptions": "offboard.client.runner",
    "FlightResult": "offboard.client.runner",
    "OffboardClient": "offboard.client.runner",
    "LyapunovGrowthMonitor": "offboard.client.safety",
    "SafetyLimits": "offboard.client.safety",
    "SafetyMonitor": "offboard.client.safety",
    "SampleScheduler": "offboard.client.scheduling",
    "TelemetryRate": "offboard.client.scheduling",
    "EstimateSettled": "offboard.client.status",
    "Phase": "offboard.client.status",
    "VehicleStatus": "offboard.client.status",
}
__getattr__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "ClientOptions",
    "FlightResult",
    "OffboardClient",
    "LyapunovGrowthMonitor",
    "SafetyLimits",
    "SafetyMonitor",
    "SampleScheduler",
    "TelemetryRate",
    "EstimateSettled",
    "Phase",
    "VehicleStatus",
]
