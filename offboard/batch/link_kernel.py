"""The offboard client's encoding of a law's step into an attitude or rates setpoint and the mock
vehicle's decoding of it, on floats, for the compiled loop through the vehicle
(:mod:`offboard.batch.vehicle_kernel`): ``offboard.link.setpoints`` and
``offboard.vehicle.setpoint_decoding``'s arithmetic through their compiled forms.
"""

from __future__ import annotations

import math
from typing import Any

from offboard.control import cascade_step as law_step
from offboard.link.setpoints import TYPE_MASK_ATTITUDE
from offboard.link.setpoints import attitude_setpoint_values_compiled as attitude_setpoint_values
from offboard.link.setpoints import rates_setpoint_values_compiled as rates_setpoint_values
from offboard.model.jit import njit
from offboard.vehicle.setpoint_decoding import RATE_LIMIT
from offboard.vehicle.setpoint_decoding import attitude_target_values_compiled as attitude_target_values
from offboard.vehicle.setpoint_decoding import rates_target_values_compiled as rates_target_values

# the encoder's and decoder's settings (``link`` argument)
LINK_RATES, LINK_LEAD, LINK_ROLL_P, LINK_PITCH_P, LINK_YAW_P = range(5)
LINK_THRUST = 5  # the client's packed thrust model (5 floats: the nominal vehicle's), its rotor count
LINK_ROTORS = 10
LINK_VEHICLE_THRUST = 11  # the vehicle's (the plant's), its rotor count
LINK_VEHICLE_ROTORS = 16
LINK_SETTINGS = 17


@njit(cache=True, error_model="numpy")
def link_setpoint(result: Any, link: Any, out: Any) -> bool:
    """The setpoint the vehicle holds (``vehicle_kernel.SETPOINT_FIELDS`` into ``out``) after the
    client encoded the law's step ``result`` (``cascade_step``'s layout) for the nominal vehicle
    and the vehicle decoded it with its own thrust model (``link``: :data:`LINK_SETTINGS`); False
    where the client would raise (a target that is not finite) or the vehicle refuse it (a rate
    beyond its limit)."""
    thrust = result[law_step.THRUST]
    rates_mode = link[LINK_RATES] != 0.0
    lead = link[LINK_LEAD] != 0.0
    kind, coefficient, omega_low, omega_max, thrust_max = (
        link[LINK_THRUST],
        link[LINK_THRUST + 1],
        link[LINK_THRUST + 2],
        link[LINK_THRUST + 3],
        link[LINK_THRUST + 4],
    )
    rotors = link[LINK_ROTORS]
    v_kind, v_coefficient, v_omega_low, v_omega_max, v_thrust_max = (
        link[LINK_VEHICLE_THRUST],
        link[LINK_VEHICLE_THRUST + 1],
        link[LINK_VEHICLE_THRUST + 2],
        link[LINK_VEHICLE_THRUST + 3],
        link[LINK_VEHICLE_THRUST + 4],
    )
    v_rotors = link[LINK_VEHICLE_ROTORS]
    if rates_mode:
        bp, bq, br = (
            result[law_step.BODY_RATES],
            result[law_step.BODY_RATES + 1],
            result[law_step.BODY_RATES + 2],
        )
        if not (math.isfinite(bp + bq + br) and math.isfinite(thrust)):
            return False  # the encoder raises NonFiniteCommand
        fp, fq, fr, normalised = rates_setpoint_values(
            bp, bq, br, thrust, kind, coefficient, omega_low, omega_max, thrust_max, rotors
        )
        if not (abs(fp) <= RATE_LIMIT and abs(fq) <= RATE_LIMIT and abs(fr) <= RATE_LIMIT):
            return False  # the vehicle refuses the setpoint
        out[0], out[1], out[2], out[3] = rates_target_values(
            fp, fq, fr, normalised, v_kind, v_coefficient, v_omega_low, v_omega_max, v_thrust_max, v_rotors
        )
    else:
        target_roll, target_pitch, target_yaw = (
            result[law_step.ATTITUDE],
            result[law_step.ATTITUDE + 1],
            result[law_step.ATTITUDE + 2],
        )
        if not (math.isfinite(target_roll + target_pitch + target_yaw) and math.isfinite(thrust)):
            return False  # the encoder raises NonFiniteCommand
        rp = result[law_step.ATTITUDE_RATES]
        rq = result[law_step.ATTITUDE_RATES + 1]
        rr = result[law_step.ATTITUDE_RATES + 2]
        qw, qx, qy, qz, heading_rate, normalised = attitude_setpoint_values(
            target_roll,
            target_pitch,
            target_yaw,
            rp,
            rq,
            rr,
            thrust,
            lead,
            link[LINK_ROLL_P],
            link[LINK_PITCH_P],
            link[LINK_YAW_P],
            kind,
            coefficient,
            omega_low,
            omega_max,
            thrust_max,
            rotors,
        )
        if not abs(heading_rate) <= RATE_LIMIT:
            return False  # the vehicle refuses the setpoint
        out[0], out[1], out[2], out[3], out[4], out[5] = attitude_target_values(
            qw,
            qx,
            qy,
            qz,
            0.0,
            0.0,
            heading_rate,
            TYPE_MASK_ATTITUDE,
            normalised,
            v_kind,
            v_coefficient,
            v_omega_low,
            v_omega_max,
            v_thrust_max,
            v_rotors,
        )
    return True
