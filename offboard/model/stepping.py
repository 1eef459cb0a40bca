"""How a simulation divides time: the control period, cut into whole RK4 steps of the plant.

``simulate``, the batch simulator and the mock vehicle step the same way, and refuse the same
rates: a control rate or an RK4 step out of range (NaN included), or a control rate that does
not divide the physics rate.
"""

from __future__ import annotations

from offboard.errors import InputError

MIN_CONTROL_RATE_HZ = 10.0  # a mission's control_rate_hz and simulate's --rate
MAX_CONTROL_RATE_HZ = 1000.0
MIN_PHYSICS_DT = 1e-5  # [s] the RK4 step: 100 kHz to 10 Hz
MAX_PHYSICS_DT = 0.1


def check_rates(physics_dt: float, control_rate_hz: float) -> None:
    """Refuse an RK4 step or a control rate out of range."""
    if not MIN_CONTROL_RATE_HZ <= control_rate_hz <= MAX_CONTROL_RATE_HZ:
        raise InputError(
            f"control rate {control_rate_hz:g} Hz: expected {MIN_CONTROL_RATE_HZ:g} to {MAX_CONTROL_RATE_HZ:g} Hz"
        )
    if not MIN_PHYSICS_DT <= physics_dt <= MAX_PHYSICS_DT:
        raise InputError(f"physics step {physics_dt:g} s: expected {MIN_PHYSICS_DT:g} to {MAX_PHYSICS_DT:g} s")


def substeps_per_control_step(physics_dt: float, control_rate_hz: float) -> int:
    """The RK4 steps in one control period; refuses what :func:`check_rates` refuses and a
    control rate that does not divide the physics rate."""
    check_rates(physics_dt, control_rate_hz)
    ratio = 1.0 / (control_rate_hz * physics_dt)
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6 * ratio:
        raise InputError(
            f"control rate {control_rate_hz:g} Hz is not a whole divisor of the physics rate "
            f"{1 / physics_dt:g} Hz (e.g. 250 or 500 Hz at 1 kHz physics)"
        )
    return n
