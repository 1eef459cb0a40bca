"""Fault injection for the mock vehicle: what can go wrong, when, and what it does (pure).

One schema (``FaultSpec``) serves both the ``faults:`` section of a mission and
``quad-offboard vehicle --faults``; ``FaultModel`` turns it into deterministic decisions
(seeded) that the mock's simulation and transport apply. Times are vehicle seconds after the
latest arming, so every flight against one vehicle sees the same faults at the same point.

    faults:
      packet_loss: 0.2          # fraction of datagrams lost, each direction, each peer
      latency: 0.02             # [s] added to every datagram, each direction
      jitter: 0.01              # [s] uniform +- around the latency (never below zero)
      telemetry_rate: {factor: 0.2, start: 5, duration: 3}      # every stream at 20 % of its rate
      position_outage: {start: 6, duration: 4, drift: 0.3}      # GPS lost; the estimate drifts [m/s]
      battery_sag: {start: 0, duration: 60, drop: 0.1}          # voltage -10 % over 60 s
      motor: {rotor: 1, efficiency: 0.7, start: 5}              # rotor 1 at 70 % thrust; 0: failed
      seed: 1

What each does on the vehicle side:

* loss, latency, jitter: applied by the mock's transport to every datagram it sends and
  receives (latency in vehicle time, so ``--speed`` does not change what the client sees);
* ``telemetry_rate``: every telemetry stream sends ``factor`` of its messages in the window;
* ``position_outage``: GPS has no fix (GPS_RAW_INT, SYS_STATUS), GLOBAL_POSITION_INT stops, and
  the estimate the vehicle reports (ODOMETRY, LOCAL_POSITION_NED) dead-reckons away from the
  truth at ``drift`` m/s; after ``autopilot.POSITION_LOSS_DELAY`` (PX4's COM_POS_FS_DELAY) a
  mode that needs a position lands (OFFBOARD attitude, rates and actuators do not); when GPS returns the
  estimate resets to the truth (ODOMETRY.reset_counter grows);
* ``battery_sag``: the pack voltage falls linearly by ``drop`` (fraction) over ``duration``;
  every rotor's thrust for a command falls with the voltage squared (rotor speed follows the
  voltage); BATTERY_STATUS and SYS_STATUS report it;
* ``motor``: rotor ``rotor`` (1-based, the preset's order) gives ``efficiency`` of its thrust
  for every command from ``start`` on (0: it stops). The autopilot does not know.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import ConfigDict, Field

from offboard.input_numbers import NumbersOnly, relocated
from offboard.model.params import VehicleParams
from offboard.model.thrust import command_from_rotor_thrust, rotor_thrust_from_command

MAX_FAULT_TIME = 1e5  # s


def _bounded(low: float, high: float, *, low_open: bool = False) -> Any:
    """The constraints of a finite float in [low, high] (or (low, high]); pydantic types them Any."""
    if low_open:
        return Field(gt=low, le=high, allow_inf_nan=False)
    return Field(ge=low, le=high, allow_inf_nan=False)


Seconds = Annotated[float, _bounded(0.0, MAX_FAULT_TIME)]
Duration = Annotated[float, _bounded(0.0, MAX_FAULT_TIME, low_open=True)]


class _Strict(NumbersOnly):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TelemetryRateDrop(_Strict):
    factor: Annotated[float, _bounded(0.0, 1.0, low_open=True)] = Field(
        description="fraction of each stream's messages sent"
    )
    start: Seconds = Field(0.0, description="[s] after arming")
    duration: Duration = Field(description="[s]")


class PositionOutage(_Strict):
    start: Seconds = Field(0.0, description="[s] after arming")
    duration: Duration = Field(description="[s]")
    drift: Annotated[float, _bounded(0.0, 10.0)] = Field(
        0.3, description="dead-reckoning drift of the reported position [m/s]"
    )


class BatterySag(_Strict):
    start: Seconds = Field(0.0, description="[s] after arming")
    duration: Duration = Field(60.0, description="time over which the voltage falls [s]")
    drop: Annotated[float, _bounded(0.0, 0.5)] = Field(description="fraction of the nominal voltage lost by the end")


class MotorFault(_Strict):
    rotor: Annotated[int, Field(ge=1, le=16)] = Field(description="1-based, in the preset's rotor order")
    efficiency: Annotated[float, _bounded(0.0, 1.0)] = Field(
        description="fraction of its thrust the rotor still gives (0: failed)"
    )
    start: Seconds = Field(0.0, description="[s] after arming")


class FaultSpec(_Strict):
    packet_loss: Annotated[float, _bounded(0.0, 0.95)] = Field(
        0.0, description="fraction of datagrams lost, each direction"
    )
    latency: Annotated[float, _bounded(0.0, 1.0)] = Field(0.0, description="delay added to every datagram [s]")
    jitter: Annotated[float, _bounded(0.0, 1.0)] = Field(0.0, description="uniform spread around the latency [s]")
    telemetry_rate: TelemetryRateDrop | None = None
    position_outage: PositionOutage | None = None
    battery_sag: BatterySag | None = None
    motor: MotorFault | None = None
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0

    @property
    def any(self) -> bool:
        return self != FaultSpec(seed=self.seed)

    @property
    def link_faults(self) -> bool:
        return self.packet_loss > 0 or self.latency > 0 or self.jitter > 0


def _in_window(elapsed: float | None, start: float, duration: float) -> bool:
    return elapsed is not None and start <= elapsed < start + duration


class FaultModel:
    """The faults of one ``FaultSpec`` as decisions at vehicle time ``t``; ``arming(t)`` moves
    the time origin of every timed fault to ``t``."""

    def __init__(self, spec: FaultSpec, rotor_count: int) -> None:
        if spec.motor is not None and spec.motor.rotor > rotor_count:
            from offboard.errors import InputError

            raise InputError(f"faults.motor.rotor {spec.motor.rotor}: the vehicle has {rotor_count} rotors")
        self.spec = spec
        self.rotor_count = rotor_count
        self._rng = random.Random(spec.seed)
        self._origin: float | None = None
        heading = self._rng.uniform(0.0, 2.0 * math.pi)
        self._drift_direction = (math.cos(heading), math.sin(heading))

    def arming(self, t: float) -> None:
        self._origin = t

    def elapsed(self, t: float) -> float | None:
        return None if self._origin is None else t - self._origin

    # ---- the link
    def drop(self) -> bool:
        p = self.spec.packet_loss
        return p > 0.0 and self._rng.random() < p

    def delay(self) -> float:
        spec = self.spec
        if spec.jitter > 0.0:
            return max(0.0, spec.latency + self._rng.uniform(-spec.jitter, spec.jitter))
        return spec.latency

    def telemetry_factor(self, t: float) -> float:
        drop = self.spec.telemetry_rate
        if drop is not None and _in_window(self.elapsed(t), drop.start, drop.duration):
            return drop.factor
        return 1.0

    # ---- the estimator
    def position_outage(self, t: float) -> float | None:
        """Seconds into a position outage at ``t``, or None outside one."""
        outage = self.spec.position_outage
        elapsed = self.elapsed(t)
        if outage is None or elapsed is None or not _in_window(elapsed, outage.start, outage.duration):
            return None
        return elapsed - outage.start

    def position_error(self, t: float) -> tuple[float, float, float, float] | None:
        """(east, north) error of the reported position [m] and of the reported velocity [m/s]
        at ``t``, ENU; None outside an outage."""
        into = self.position_outage(t)
        outage = self.spec.position_outage
        if into is None or outage is None:
            return None
        drift = outage.drift
        east, north = self._drift_direction
        return (drift * into * east, drift * into * north, drift * east, drift * north)

    # ---- power and motors
    def voltage_fraction(self, t: float) -> float:
        sag = self.spec.battery_sag
        elapsed = self.elapsed(t)
        if sag is None or elapsed is None or elapsed < sag.start:
            return 1.0
        return 1.0 - sag.drop * min(1.0, (elapsed - sag.start) / sag.duration)

    def thrust_scales(self, t: float) -> tuple[float, ...]:
        """Per rotor: the fraction of its nominal thrust it gives for any command at ``t``."""
        voltage = self.voltage_fraction(t)
        scales = [voltage * voltage] * self.rotor_count
        motor = self.spec.motor
        elapsed = self.elapsed(t)
        if motor is not None and elapsed is not None and elapsed >= motor.start:
            scales[motor.rotor - 1] *= motor.efficiency
        return tuple(scales)


def degraded_commands(params: VehicleParams, commands: Sequence[float], scales: Sequence[float]) -> tuple[float, ...]:
    """The commands that make each rotor give ``scale`` of the thrust ``commands`` ask for
    (through the vehicle's thrust model, ``offboard.model.thrust``)."""
    model = params.thrust
    return tuple(
        u if scale == 1.0 else float(command_from_rotor_thrust(model, scale * rotor_thrust_from_command(model, u)))
        for u, scale in zip(commands, scales, strict=True)
    )


def fault_spec_from_mapping(data: object, origin: str = "faults") -> FaultSpec:
    """Validate a mapping (the mission's ``faults:`` section, or ``--faults``) as a FaultSpec;
    InputError naming ``origin`` and each key that is wrong."""
    from pydantic import ValidationError

    from offboard.errors import InputError

    if not isinstance(data, dict):
        raise InputError(f"{origin}: expected a mapping of fault keys, got {type(data).__name__}")
    try:
        return FaultSpec.model_validate(data)
    except ValidationError as error:
        problems = []
        for item in map(relocated, error.errors()):
            where = ".".join(str(part) for part in item["loc"]) or "(top level)"
            message = "unknown key" if item["type"] == "extra_forbidden" else item["msg"]
            if item["type"] not in ("missing", "extra_forbidden") and not isinstance(item.get("input"), (dict, list)):
                message += f" (got {item.get('input')!r})"
            problems.append(f"{origin}.{where}: {message}")
        raise InputError("; ".join(problems)) from None
