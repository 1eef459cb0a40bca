"""``quad-offboard check MISSION``: validate a mission (its file, every number, the gains and the
whole timeline against the vehicle: ``missions.check_mission``) and print what it will fly and
the peaks each segment asks for (exit 2 if bad, with the same verdict ``fly`` gives)."""

from __future__ import annotations

from offboard.errors import InputError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "check", help="validate a mission (name, mission.yaml or QGC .plan) and summarise it"
    )
    parser.add_argument("mission", metavar="MISSION", help="bundled mission name, mission.yaml or .plan file")
    parser.set_defaults(func=run)


def run(args) -> int:
    from offboard.missions import describe, load_mission  # the schema and the laws: not for --help

    mission = load_mission(args.mission)
    from offboard.control import make_controller
    from offboard.model.jit import plain_python

    try:  # the gains are the control engineer's schema: let make_controller judge them, for the mode flown
        with plain_python():  # nothing flies here: numba is not worth loading
            make_controller(mission.controller, mission.vehicle, mission.gains, mission.setpoint)
    except InputError as error:
        raise InputError(f"{mission.source}: gains: {error}") from None
    for line in describe(mission):
        print(line)
    print("ok")
    return 0
