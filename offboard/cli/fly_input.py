"""``quad-offboard fly``'s input: the mission, law, vehicle, links, MQTT URL and log directory
checked before any socket is opened, and the members of a fleet."""

from __future__ import annotations

import math
import time
from pathlib import Path

from offboard.errors import InputError
from offboard.setpoint_modes import LINK_SETPOINTS

SETPOINT_CHOICES = LINK_SETPOINTS
MAX_FLEET = 16  # vehicles of one fly command (each mock is a process; 2 cores fly about 4 at 100 Hz)


def prepare(args):
    """Everything that can be wrong with the input, checked before any socket is opened: the
    files, the arguments, the gains, and the whole timeline (built from home, yaw 0: the flight
    rebuilds it about the position at arming, and positions are relative to it)."""
    from offboard.link.url import parse_url
    from offboard.missions import check_mission, load_mission
    from offboard.model.params import load_params
    from offboard.mqtt import parse_mqtt_url
    from offboard.sim import make_mission_controller
    from offboard.vehicle.config import MAX_SPEED, MIN_SPEED, speed_in_range

    mission = load_mission(args.mission)
    if args.vehicle:
        params = load_params(args.vehicle)
        mission = mission.replace(vehicle=params, vehicle_name=str(args.vehicle))
    if args.controller and args.controller != mission.controller:
        # the mission's gains belong to its own law: the override flies with default gains
        mission = mission.replace(controller=args.controller, gains={})
    if args.setpoint:
        mission = mission.replace(setpoint=args.setpoint)
    if not speed_in_range(args.speed):
        raise InputError(f"--speed {args.speed:g}: expected a factor in [{MIN_SPEED:g}, {MAX_SPEED:g}]")
    members = fleet_members(args, parse_url)
    args.members = members
    timeout = args.connect_timeout
    if timeout is not None and not (math.isfinite(timeout) and 0.0 < timeout <= 3600.0):
        raise InputError(f"--connect-timeout {timeout:g}: expected seconds in (0, 3600]")
    address = members[0][1]
    if address is not None and args.speed != 1.0:
        raise InputError("--speed applies to the embedded mock vehicle only; not with --connect")
    if address is not None and mission.wind is not None:
        raise InputError(
            f"{mission.source}: wind: blows in the embedded mock vehicle and simulate only; with "
            "--connect start the vehicle with `quad-offboard vehicle --wind ...` instead"
        )
    if address is not None and args.estimator is not None:
        raise InputError("--estimator applies to the embedded mock vehicle only; not with --connect")
    if args.estimator is not None:
        from offboard.model.estimator import load_estimator

        load_estimator(args.estimator)  # refused here, before the mock starts
    if address is not None and mission.faults is not None and mission.faults.any:
        raise InputError(
            f"{mission.source}: faults: are injected by the embedded mock vehicle only; with --connect "
            "start the vehicle with `quad-offboard vehicle --faults ...` instead"
        )
    mqtt = parse_mqtt_url(args.mqtt) if args.mqtt else None
    if mqtt is not None:
        mqtt.tls_context()  # unreadable TLS files are refused now, not when the bridge starts mid-flight
    try:
        controller = make_mission_controller(mission)
    except InputError as error:
        if not mission.gains:  # an unknown --controller: its message names it
            raise
        raise InputError(f"{mission.source}: gains: {error}") from None
    check_mission(mission)
    log_dir = Path(args.log_dir) if args.log_dir else Path("logs") / f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    return mission, controller, address, mqtt, log_dir


def fleet_members(args, parse_url) -> list[tuple[int | None, object]]:
    """[(system id or None, LinkAddress or None for an embedded mock)], one per vehicle to fly."""
    connects = list(getattr(args, "connect", None) or [])
    sysids = list(getattr(args, "sysid", None) or [])
    for sysid in sysids:
        if not 1 <= sysid <= 255:
            raise InputError(f"--sysid {sysid}: expected a MAVLink system id in 1..255")
    vehicles = getattr(args, "vehicles", None)
    if vehicles is not None:
        if connects:
            raise InputError("--vehicles N flies embedded mock vehicles; for real ones repeat --connect URL --sysid K")
        if sysids:
            raise InputError("--vehicles N numbers its mock vehicles 1..N itself: no --sysid with it")
        if not 1 <= vehicles <= MAX_FLEET:
            raise InputError(f"--vehicles {vehicles}: expected 1..{MAX_FLEET}")
        spacing = getattr(args, "spacing", 3.0)
        if not (math.isfinite(spacing) and 0.0 <= spacing <= 1000.0):
            raise InputError(f"--spacing {spacing:g}: expected metres in [0, 1000]")
        return [(k, None) for k in range(1, vehicles + 1)]
    if len(connects) <= 1:
        if len(sysids) > 1:
            raise InputError(
                f"--sysid given {len(sysids)} times with {len(connects)} --connect: a fleet gives "
                "each vehicle its --connect URL --sysid K pair"
            )
        return [(sysids[0] if sysids else None, parse_url(connects[0]) if connects else None)]
    if len(sysids) != len(connects):
        raise InputError(
            f"{len(connects)} --connect URLs need as many --sysid, one per vehicle in the same order "
            f"(got {len(sysids)})"
        )
    for what, values in (("--sysid", sysids), ("--connect", connects)):
        repeated = sorted({v for v in values if values.count(v) > 1})
        if repeated:
            raise InputError(f"{what} {repeated[0]} given twice: each vehicle of a fleet needs its own")
    return [(sysid, parse_url(url)) for sysid, url in zip(sysids, connects, strict=True)]
