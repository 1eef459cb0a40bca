"""What a mock vehicle is started with (``VehicleServer(VehicleConfig(...))``), validated."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from offboard.errors import InputError
from offboard.faults import FaultSpec
from offboard.model.params import VehicleParams
from offboard.model.wind import WindSpec

DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)


# vehicle seconds per wall second: at 0.01 a 45 s mission takes 75 min; at 1000 a 4 ms control
# period has 4 us of wall time, already faster than a tick runs (0: as fast as it runs)
MIN_SPEED = 0.01
MAX_SPEED = 1000.0


def speed_in_range(speed: float) -> bool:
    """Whether ``speed`` is a pacing factor the mock vehicle flies (finite, in range)."""
    return MIN_SPEED <= speed <= MAX_SPEED


@dataclass
class VehicleConfig:
    vehicle: str | VehicleParams = "x500"
    speed: float = 1.0  # 0 = as fast as possible
    lockstep: bool = False
    home: tuple[float, float, float] = DEFAULT_HOME  # lat [deg], lon [deg], alt AMSL [m]
    api_address: str = "127.0.0.1"
    api_port: int = 14540  # where the API link sends; 0 disables the link
    gcs_address: str = "127.0.0.1"
    gcs_port: int = 14550  # where the GCS link sends; 0 disables the link
    bind_address: str = "127.0.0.1"
    api_bind_port: int = 0  # local port of the API link (0: any free port)
    gcs_bind_port: int = 0
    serial: str | None = None  # "DEVICE[:BAUD]": a serial port as a link (offboard.link.url)
    tcp_port: int | None = None  # a TCP server on bind_address:tcp_port, a link per connection (0: any free port)
    control_rate_hz: float = 250.0
    physics_rate_hz: float = 1000.0
    system_id: int = 1
    component_id: int = 1
    parameters: dict[str, float] = field(default_factory=dict)  # initial overrides
    signing_key: bytes | None = None  # MAVLink 2 signing: sign everything, check what is signed
    require_signing: bool = False  # refuse unsigned packets too (needs signing_key)
    faults: FaultSpec | None = None  # injected faults (offboard.faults)
    estimator: str | None = None  # what the telemetry reports: None/"ideal" the truth, "px4_sih" or a file
    seed: int = 0  # of the estimator model's noise and the turbulence
    wind: WindSpec | None = None  # steady wind + Dryden turbulence

    def validated(self) -> VehicleConfig:
        if not (self.speed == 0 or speed_in_range(self.speed)):
            raise InputError(
                f"speed {self.speed!r}: expected 0 (as fast as possible) or a factor in [{MIN_SPEED:g}, {MAX_SPEED:g}]"
            )
        lat, lon, alt = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise InputError(f"home {self.home!r}: latitude in [-90, 90], longitude in [-180, 180], finite altitude")
        for name in ("api_port", "gcs_port", "api_bind_port", "gcs_bind_port"):
            port = getattr(self, name)
            if not (isinstance(port, int) and 0 <= port <= 65535):
                raise InputError(f"{name.replace('_', '-')} {port!r}: must be a UDP port 0..65535")
        if self.tcp_port is not None and not (isinstance(self.tcp_port, int) and 0 <= self.tcp_port <= 65535):
            raise InputError(f"tcp {self.tcp_port!r}: must be a TCP port 0..65535")
        if self.serial is not None:
            from offboard.link.url import parse_serial_device

            parse_serial_device(self.serial, f"--serial {self.serial}")
        if not (isinstance(self.system_id, int) and 1 <= self.system_id <= 250):
            raise InputError(f"--sysid {self.system_id!r}: a MAVLink system id in 1..250")
        if self.require_signing and self.signing_key is None:
            raise InputError("--require-signing needs --signing-key FILE")
        return self
