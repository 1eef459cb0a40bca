"""How long an offboard setpoint takes to act on PX4 SITL, against the mock vehicle.

Flies PX4 SITL SIH (``PX4_SITL_DIR``) in OFFBOARD with pymavlink alone: streams
SET_ATTITUDE_TARGET in answer to each ODOMETRY, arms, climbs, then gives ``--steps`` pulses,
each sent in answer to the ODOMETRY sample of vehicle time T: with ``--mode rates`` (type_mask
128) a roll rate of ``--rate`` rad/s, with ``--mode attitude`` (type_mask 7) a roll of ``--rate``
rad about the heading held since take-off, each followed by its opposite. The same pulses are
flown by the mock vehicle's autopilot (``offboard.vehicle.simulation.SimulatedVehicle``,
``px4_sih``), the pulse applied from the tick that starts at T as ``simulate`` applies a
setpoint sent with no latency. For each pulse it prints when the roll rate or the roll
(ODOMETRY's; the mock's true state) first reaches 10, 30 and 50 % of the pulse, in vehicle time
after T; PX4's minus the mock's is the delay the mock leaves out.

    PX4_SITL_DIR=... .venv/bin/python tools/measure_px4_setpoint_delay.py [--mode attitude --rate 0.2] [--steps 6]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from offboard.model import frames  # noqa: E402

FRACTIONS = (0.1, 0.3, 0.5)
PULSE = {"rates": 0.12, "attitude": 0.4}  # [s] of the pulse, then the opposite as long, then none
SPACING = 1.0  # [s] between pulses
ODOMETRY_ID = 331
OFFBOARD_MAIN_MODE = 6
CLIMB = 0.62  # normalised thrust of the 1.5 s climb before the pulses


def hover_fraction() -> float:
    """px4_sih's hover thrust as a fraction of its maximum (SET_ATTITUDE_TARGET's thrust)."""
    from offboard.model.params import load_params
    from offboard.model.thrust import normalized_from_collective

    params = load_params("px4_sih")
    return normalized_from_collective(params, params.hover_thrust)


def crossings(times, values, start: float, level: float) -> list[float]:
    """Vehicle time after ``start`` at which ``values`` first reach each fraction of ``level``
    (linear interpolation between samples); NaN when never."""
    out = []
    for fraction in FRACTIONS:
        target = fraction * level
        found = float("nan")
        previous = None
        for t, v in zip(times, values, strict=True):
            if t < start:
                continue
            if v >= target:
                if previous is None:
                    found = t - start
                else:
                    t0, v0 = previous
                    found = t0 + (target - v0) / (v - v0) * (t - t0) - start
                break
            previous = (t, v)
        out.append(found)
    return out


def pulse_rate(t: float, starts: list[float], rate: float, mode: str) -> float:
    length = PULSE[mode]
    for start in starts:
        if start <= t < start + length:
            return rate
        if start + length <= t < start + 2 * length:
            return -rate
    return 0.0


def fly_px4(steps: int, rate: float, speed: float, mode: str) -> list[list[float]]:
    from offboard import sitl

    px4 = sitl.start_free(first_instance=6, speed=speed, attempts=3, niceness=10)
    try:
        conn = mavutil.mavlink_connection(
            px4.url.replace("udpin://", "udpin:"), source_system=245, source_component=190
        )
        if conn.wait_heartbeat(timeout=60 / speed) is None:
            raise SystemExit("no heartbeat from PX4")
        target = (conn.target_system, 1)

        def command(cmd: int, *params: float) -> None:
            conn.mav.command_long_send(*target, cmd, 0, *(list(params) + [0.0] * 7)[:7])

        command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ODOMETRY_ID, 4000)
        samples: list[tuple[float, float]] = []
        phase = "settle"
        t_phase = None
        starts: list[float] = []
        held_yaw = None
        hover = hover_fraction()
        deadline = time.monotonic() + 120.0 / speed + 60.0
        while time.monotonic() < deadline:
            msg = conn.recv_match(type="ODOMETRY", blocking=True, timeout=5.0)
            if msg is None:
                raise SystemExit("ODOMETRY stopped")
            t = msg.time_usec / 1e6
            samples.append((t, msg.rollspeed if mode == "rates" else frames.quaternion_to_euler(msg.q)[0]))
            thrust, pulse = 0.0, 0.0
            if phase == "settle" and t > 10.0:
                phase, t_phase = "stream", t
            elif phase == "stream" and t - t_phase > 1.5:
                command(mavlink.MAV_CMD_DO_SET_MODE, 1, OFFBOARD_MAIN_MODE)
                command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                phase, t_phase = "climb", t
            elif phase == "climb":
                thrust = CLIMB
                if t - t_phase > 1.5:
                    phase, t_phase = "hover", t
                    starts = [t + 1.0 + k * SPACING for k in range(steps)]
            elif phase == "hover":
                thrust = hover
                pulse = pulse_rate(t, starts, rate, mode)
                if t > starts[-1] + SPACING:
                    break
            if mode == "rates":
                conn.mav.set_attitude_target_send(
                    int(t * 1000) & 0xFFFFFFFF, *target, 128, [1.0, 0.0, 0.0, 0.0], pulse, 0.0, 0.0, thrust
                )
            else:  # a roll of ``pulse`` about the heading held since take-off (NED, FRD)
                yaw = frames.quaternion_to_euler(msg.q)[2] if held_yaw is None else held_yaw
                if phase in ("climb", "hover") and held_yaw is None:
                    held_yaw = yaw
                q = frames.euler_to_quaternion(pulse, 0.0, yaw)
                conn.mav.set_attitude_target_send(
                    int(t * 1000) & 0xFFFFFFFF, *target, 7, list(q), 0.0, 0.0, 0.0, thrust
                )
        # each pulse starts at the first ODOMETRY at or after its start: the one answered with it
        times = [t for t, _ in samples]
        answered = [next(t for t in times if t >= start) for start in starts]
        return [crossings(times, [v for _, v in samples], start, rate) for start in answered]
    finally:
        px4.stop()


def fly_mock(steps: int, rate: float, mode: str) -> list[list[float]]:
    from offboard.model.params import load_params
    from offboard.vehicle.modes import NavState
    from offboard.vehicle.setpoints import AttitudeSetpoint, RatesSetpoint
    from offboard.vehicle.simulation import SimulatedVehicle

    params = load_params("px4_sih")
    vehicle = SimulatedVehicle(params)
    autopilot = vehicle.autopilot
    full = params.max_collective_thrust
    hover = hover_fraction()
    for _ in range(300):
        vehicle.tick(RatesSetpoint((0.0, 0.0, 0.0), 0.0))
    autopilot.set_mode(NavState.OFFBOARD)
    autopilot.arm()
    for _ in range(375):
        vehicle.tick(RatesSetpoint((0.0, 0.0, 0.0), CLIMB * full))
    first = vehicle.t + 1.0
    starts = [first + k * SPACING for k in range(steps)]
    times, values = [], []
    while vehicle.t < starts[-1] + SPACING:
        value = pulse_rate(vehicle.t, starts, rate, mode)
        if mode == "rates":
            setpoint = RatesSetpoint((value, 0.0, 0.0), hover * full)
        else:
            setpoint = AttitudeSetpoint(frames.euler_to_quaternion(value, 0.0, 0.0), hover * full)
        state = vehicle.tick(setpoint)
        times.append(state.t)
        values.append(state.p if mode == "rates" else state.roll)
    return [crossings(times, values, start, rate) for start in starts]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--rate", type=float, default=1.0, help="pulse roll rate [rad/s]")
    parser.add_argument(
        "--mode", choices=("rates", "attitude"), default="rates", help="a rate pulse or a roll pulse [rad]"
    )
    parser.add_argument("--speed", type=float, default=2.0, help="PX4 SITL speed factor")
    args = parser.parse_args()
    mock = fly_mock(args.steps, args.rate, args.mode)
    px4 = fly_px4(args.steps, args.rate, args.speed, args.mode)
    print("vehicle time [ms] after the answered sample to reach 10/30/50 % of the pulse")
    for k, (m, p) in enumerate(zip(mock, px4, strict=True)):
        cells = "  ".join(f"{1000 * a:5.1f}/{1000 * b:5.1f}" for a, b in zip(m, p, strict=True))
        print(f"pulse {k + 1}: mock/PX4 {cells}")
    for i, fraction in enumerate(FRACTIONS):
        gaps = [1000 * (p[i] - m[i]) for m, p in zip(mock, px4, strict=True)]
        print(
            f"{fraction:.0%}: PX4 - mock median {statistics.median(gaps):.1f} ms"
            f" ({min(gaps):.1f} to {max(gaps):.1f}) over {len(gaps)} pulses"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
