"""The JSON payloads on the wire (schema version ``SCHEMA_VERSION``): telemetry out, commands in, acks out.

Every object the bridge publishes carries ``"schema": SCHEMA_VERSION``; the number goes up when
a field changes meaning or goes away (new fields may be added within a version). A command may
carry ``schema``; one for another version is refused, since its fields may mean other things.

Telemetry: one object per sample, fields ``TELEMETRY_FIELDS`` (table in README.md, "MQTT").
Frames are the paper's: inertial ENU (z up), body FLU, ZYX Euler; SI units, radians; JSON has no
NaN, so a value the flight loop does not know (yet) is ``null``.

Command: ``{"command": C, "id": optional str <= 64, "sysid": optional int, "schema": optional,
"position": [x, y, z] for goto only}``, no other key, at most ``MAX_COMMAND_BYTES``. ``sysid``,
when given, must be the vehicle's: a command for another vehicle is ignored (not acked; that
vehicle acks it). Ack: ``{"schema", "sysid", "id", "command", "result": "accepted"|"rejected",
"reason": null or why}``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from offboard.model.state import STATE_FIELDS

SCHEMA_VERSION = 2
COMMANDS = ("hold", "resume", "land", "abort", "goto")
MAX_COMMAND_BYTES = 4096
MAX_COORDINATE = 10000.0  # [m] a goto component; the geofence decides what is reachable

TELEMETRY_FIELDS = (
    "schema",
    "sysid",
    "seq",
    "t",
    "mission_time",
    "phase",
    "mode",
    "armed",
    "segment",
    *STATE_FIELDS,
    "x_ref",
    "y_ref",
    "z_ref",
    "vx_ref",
    "vy_ref",
    "vz_ref",
    "yaw_ref",
    "position_error",
    "link_age",
    "missed_deadlines",
    "dropped",
)


# ---------------------------------------------------------------------------- what goes out
@dataclass(slots=True)
class TelemetrySample:
    """One sample of the flight for ``MqttBridge.offer()``: the State (ENU/FLU, SI, radians) and context.

    ``state`` is any object with the attributes of ``offboard.model.state.State``;
    ``reference`` any object with ``position``, ``velocity`` (ENU tuples) and ``yaw`` (a
    ``ReferencePoint``). Values are copied when the sample is accepted, so the caller may reuse
    its objects afterwards."""

    state: Any
    segment: str = ""
    reference: Any = None
    mission_time: float | None = None
    position_error: float | None = None
    phase: str = ""
    mode: str = ""
    armed: bool | None = None
    link_age: float | None = None
    missed_deadlines: int = 0

    @classmethod
    def from_live_status(cls, status: dict, state, reference=None) -> TelemetrySample:
        """From ``OffboardClient.live_status()`` and the newest State (for a watcher task)."""
        flying = status.get("phase") == "flying"
        return cls(
            state=state,
            segment=status.get("segment") or "",
            reference=reference,
            mission_time=status.get("t") if flying else None,
            position_error=status.get("error") if flying else None,
            phase=status.get("phase") or "",
            mode=status.get("mode") or "",
            armed=status.get("armed"),
            link_age=status.get("link_age"),
            missed_deadlines=int(status.get("missed") or 0),
        )


def finite_or_none(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None  # JSON has no NaN/inf


def telemetry_record(sample: TelemetrySample, sysid: int | None = None) -> dict:
    """The telemetry JSON object of a sample (``seq``/``dropped`` are set when it is published)."""
    state = sample.state
    record: dict[str, Any] = {
        "schema": SCHEMA_VERSION,
        "sysid": sysid,
        "seq": None,
        "t": finite_or_none(state.t),
        "mission_time": finite_or_none(sample.mission_time),
        "phase": sample.phase,
        "mode": sample.mode,
        "armed": None if sample.armed is None else bool(sample.armed),
        "segment": sample.segment,
    }
    for name in STATE_FIELDS:
        record[name] = finite_or_none(getattr(state, name))
    ref = sample.reference
    if ref is None:
        record.update(x_ref=None, y_ref=None, z_ref=None, vx_ref=None, vy_ref=None, vz_ref=None, yaw_ref=None)
    else:
        (record["x_ref"], record["y_ref"], record["z_ref"]) = (finite_or_none(v) for v in ref.position)
        (record["vx_ref"], record["vy_ref"], record["vz_ref"]) = (finite_or_none(v) for v in ref.velocity)
        record["yaw_ref"] = finite_or_none(ref.yaw)
    record["position_error"] = finite_or_none(sample.position_error)
    record["link_age"] = finite_or_none(sample.link_age)
    record["missed_deadlines"] = int(sample.missed_deadlines)
    record["dropped"] = 0
    return record


# ---------------------------------------------------------------------------- what comes in
Coordinate = Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)


class _CommandMessage(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    command: Literal["hold", "resume", "land", "abort", "goto"]
    id: str | None = Field(default=None, max_length=64)
    sysid: int | None = Field(default=None, ge=1, le=255)
    schema_: int | None = Field(default=None, alias="schema")
    position: tuple[float, float, float] | None = None


_FIELD_NAMES = ("command", "id", "sysid", "schema", "position")


@dataclass(frozen=True, slots=True)
class RemoteCommand:
    """A validated remote command: ``command`` in COMMANDS, ``id`` as sent (or None); ``position``
    (ENU m, relative to home) for goto; ``sysid`` the vehicle it names, or None for whichever hears it."""

    command: str
    id: str | None = None
    position: tuple[float, float, float] | None = None
    sysid: int | None = None
    received_wall: float = 0.0  # time.time() when it arrived


class CommandRejected(ValueError):
    """Why a command message was refused; the text goes into the ack."""


def parse_command(payload: bytes | str) -> RemoteCommand:
    """Validate one command payload; CommandRejected names the field and what was wrong."""
    if isinstance(payload, str):
        payload = payload.encode()
    if len(payload) > MAX_COMMAND_BYTES:
        raise CommandRejected(f"payload of {len(payload)} bytes exceeds {MAX_COMMAND_BYTES}")
    try:
        data = json.loads(payload)
    except (UnicodeDecodeError, ValueError) as error:
        raise CommandRejected(f"payload is not JSON: {error}") from None
    if not isinstance(data, dict):
        raise CommandRejected(f'payload is a JSON {type(data).__name__}, expected an object like {{"command": "hold"}}')
    if isinstance(data.get("position"), list):  # JSON has no tuples; strict mode wants one
        data = {**data, "position": tuple(data["position"])}
    try:
        message = _CommandMessage.model_validate(data)
    except ValidationError as error:
        problems = []
        for item in error.errors():
            where = ".".join(str(part) for part in item["loc"]) or "payload"
            if item["type"] == "extra_forbidden":
                problems.append(f"field {where!r}: unknown field (allowed: {', '.join(map(repr, _FIELD_NAMES))})")
            elif item["type"] == "missing" and where == "command":
                problems.append(f"field {where!r}: missing (one of {', '.join(COMMANDS)})")
            elif item["type"] == "missing":
                problems.append(f"field {where!r}: missing")
            else:
                problems.append(f"field {where!r}: {item['msg']} (got {item.get('input')!r})")
        raise CommandRejected("; ".join(problems)) from None
    if message.schema_ is not None and message.schema_ != SCHEMA_VERSION:
        raise CommandRejected(f"field 'schema': version {message.schema_} is not this vehicle's {SCHEMA_VERSION}")
    position = message.position
    if message.command == "goto":
        if position is None:
            raise CommandRejected("field 'position': missing (goto needs [x, y, z] in m, ENU relative to home)")
        bad = [v for v in position if not (math.isfinite(v) and abs(v) <= MAX_COORDINATE)]
        if bad:
            raise CommandRejected(
                f"field 'position': {bad[0]!r} is not a finite coordinate within +-{MAX_COORDINATE:g} m"
            )
    elif position is not None:
        raise CommandRejected(f"field 'position': only goto takes a position, not {message.command}")
    return RemoteCommand(message.command, message.id, position, message.sysid, time.time())


def addressed_sysid(payload) -> int | None:
    """The integer ``sysid`` a payload names, even if the rest of it is invalid (else None)."""
    try:
        data = json.loads(payload)
        value = data.get("sysid") if isinstance(data, dict) else None
        return value if isinstance(value, int) and not isinstance(value, bool) else None
    except Exception:
        return None


def readable_id(payload) -> str | None:
    """The ``id`` of a rejected command, if it is readable, so the sender can match the ack."""
    try:
        data = json.loads(payload)
        value = data.get("id") if isinstance(data, dict) else None
        return value if isinstance(value, str) and len(value) <= 64 else None
    except Exception:
        return None


def ack_record(sysid: int | None, command_id: str | None, command: str | None, reason: str | None) -> dict:
    return {
        "schema": SCHEMA_VERSION,
        "sysid": sysid,
        "id": command_id,
        "command": command,
        "result": "rejected" if reason else "accepted",
        "reason": reason or None,
    }
