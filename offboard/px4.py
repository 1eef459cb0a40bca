"""PX4's dialect on MAVLink: the facts both the offboard client and the mock vehicle speak.

PX4 packs its flight mode into HEARTBEAT.custom_mode (and MAV_CMD_DO_SET_MODE param2/param3) as
``custom_mode = main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h). This module is the one
home of those mode numbers, their names, the packing, and the capability/health bits PX4 uses;
`offboard.link.px4` (client) and `offboard.vehicle.modes` (mock) build on it.
"""

from __future__ import annotations

import enum
import struct

from pymavlink.dialects.v20 import common as mavlink


class MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


# Bit 10 of AUTOPILOT_VERSION.capabilities; this pymavlink names it RESERVED3 (it was
# MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET, which current PX4 no longer sets). The mock sets it
# because it accepts SET_ACTUATOR_CONTROL_TARGET; the client flies "actuators" only if it is set.
CAPABILITY_SET_ACTUATOR_TARGET = 1024

# SYS_STATUS sensor bit in which PX4 reports its pre-arm checks (present/enabled/health).
PREARM_CHECK_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def encode_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode for PX4 mode numbers (e.g. OFFBOARD 393216, AUTO.LOITER 50593792)."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a HEARTBEAT.custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def known_mode_name(main_mode: int, sub_mode: int = 0) -> str | None:
    """PX4's name for mode numbers (``POSCTL``, ``AUTO.LAND``...), None for numbers PX4 does not
    define. The sub mode counts only under AUTO; AUTO with sub mode 0 is plain ``AUTO``."""
    main_mode, sub_mode = int(main_mode), int(sub_mode)
    if main_mode not in _MAIN_NAMES:
        return None
    if main_mode == MainMode.AUTO and sub_mode:
        name = _AUTO_NAMES.get(sub_mode)
        return None if name is None else f"AUTO.{name}"
    return _MAIN_NAMES[main_mode]


def mode_name(main_mode: int, sub_mode: int = 0) -> str:
    """A readable name for PX4 mode numbers, for messages (``AUTO.MISSION``, ``MANUAL``...)."""
    name = known_mode_name(main_mode, sub_mode)
    if name is not None:
        return name
    if int(main_mode) in _MAIN_NAMES:
        return f"AUTO sub mode {sub_mode}"
    return f"main mode {main_mode}"


_MAIN_NAMES = {int(mode): mode.name for mode in MainMode}
_AUTO_NAMES = {int(mode): mode.name for mode in AutoSubMode}


# PARAM_VALUE / PARAM_SET carry every value in a float field. PX4 copies the bytes of integer
# parameters into it ("bytewise", MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) instead of
# converting the number: INT32 4 travels as the float whose bits are 0x00000004.
_INTEGER_PARAM_FORMATS = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B",
    mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H",
    mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def param_from_wire(raw: float, param_type: int) -> float:
    """The number a bytewise-encoded PARAM_VALUE.param_value stands for."""
    fmt = _INTEGER_PARAM_FORMATS.get(int(param_type))
    if fmt is None:
        return float(raw)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, struct.pack("<f", raw)[:size])[0])


def param_to_wire(value: float, param_type: int) -> float:
    """The float that carries ``value`` bytewise (the inverse of :func:`param_from_wire`)."""
    fmt = _INTEGER_PARAM_FORMATS.get(int(param_type))
    if fmt is None:
        return float(value)
    packed = struct.pack(fmt, int(value)).ljust(4, b"\0")
    return struct.unpack("<f", packed)[0]
