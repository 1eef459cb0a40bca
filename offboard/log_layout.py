"""The row layout of ``flight.csv`` (the contract is in :mod:`offboard.log`): the file names,
the column groups and :class:`LogLayout`, which turns one control step into one row."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from offboard.model.state import STATE_FIELDS

CSV_NAME = "flight.csv"
SUMMARY_NAME = "summary.json"

STATE_COLUMNS = STATE_FIELDS
REFERENCE_COLUMNS = (
    "x_ref",
    "y_ref",
    "z_ref",
    "vx_ref",
    "vy_ref",
    "vz_ref",
    "ax_ref",
    "ay_ref",
    "az_ref",
    "yaw_ref",
    "yaw_rate_ref",
)
COMMAND_COLUMNS = (
    "thrust",
    "torque_x",
    "torque_y",
    "torque_z",
    "roll_cmd",
    "pitch_cmd",
    "yaw_cmd",
    "p_cmd",
    "q_cmd",
    "r_cmd",
)
FEASIBILITY_COLUMNS = ("feasible", "given_up_thrust", "given_up_torque_x", "given_up_torque_y", "given_up_torque_z")
ESTIMATE_COLUMNS = ("mass_est", "drag_est_x", "drag_est_y", "drag_est_z", "force_est_x", "force_est_y", "force_est_z")
REQUIRED_COLUMNS = ("t", "segment", *STATE_COLUMNS, "x_ref", "y_ref", "z_ref", "yaw_ref", "thrust")
NAN = float("nan")


class LogLayout:
    """Column names and the row builder shared by both writers."""

    def __init__(
        self,
        motor_count: int = 4,
        lyapunov_keys: Iterable[str] = (),
        extra_columns: Iterable[str] = (),
        error_keys: Iterable[str] = (),
    ):
        self.motor_count = int(motor_count)
        self.lyapunov_keys = tuple(lyapunov_keys)
        self.error_keys = tuple(error_keys)
        self.extra_columns = tuple(extra_columns)
        self.numeric_columns = (
            ("t",)
            + STATE_COLUMNS
            + REFERENCE_COLUMNS
            + COMMAND_COLUMNS
            + tuple(f"motor_{i + 1}" for i in range(self.motor_count))
            + ("error", "lyapunov")
            + tuple(f"V_{k}" for k in self.lyapunov_keys)
            + FEASIBILITY_COLUMNS
            + ESTIMATE_COLUMNS
            + tuple(f"E_{k}" for k in self.error_keys)
            + self.extra_columns
        )
        self.columns = ("t", "segment") + self.numeric_columns[1:]
        self._nan_motors = (NAN,) * self.motor_count
        self._nan_extra = (NAN,) * len(self.extra_columns)
        self._nan_lyapunov = (NAN,) * len(self.lyapunov_keys)
        self._nan_errors = (NAN,) * len(self.error_keys)
        self._nan_command = ((NAN,) * 10, (NAN,) * len(FEASIBILITY_COLUMNS), (NAN,) * len(ESTIMATE_COLUMNS))
        self.row_format = "%.9g,%s," + ",".join(["%.9g"] * (len(self.numeric_columns) - 1)) + "\n"

    def row(self, t, state, reference, command=None, motors=None, extra=None) -> tuple[float, ...]:
        """The numeric row (``t`` first, without ``segment``) and the position error."""
        px, py, pz = reference.position
        vx, vy, vz = reference.velocity
        ax, ay, az = reference.acceleration
        ex, ey, ez = state.x - px, state.y - py, state.z - pz
        if command is None:
            command_part, feasibility_part, estimate_part = self._nan_command
            lyapunov = errors = {}
        else:
            (tx, ty, tz), (rc, pc, yc), (pr, qr, rr) = command.torque, command.attitude, command.body_rates
            command_part = (command.thrust, tx, ty, tz, rc, pc, yc, pr, qr, rr)
            feasibility_part = (1.0 if command.feasible else 0.0, *command.given_up)
            estimate_part = (command.mass_estimate, *command.drag_estimate, *command.force_estimate)
            lyapunov = command.lyapunov
            errors = command.error_norms
        if motors is None:
            motor_part = self._nan_motors
        else:
            motor_part = (
                motors if type(motors) is tuple else tuple(motors.tolist() if hasattr(motors, "tolist") else motors)
            )
            if len(motor_part) != self.motor_count:
                motor_part = (motor_part + self._nan_motors)[: self.motor_count]
        lyapunov_part = tuple(map(lyapunov.get, self.lyapunov_keys, self._nan_lyapunov))  # get(key, NaN)
        return (  # one tuple display: no intermediate tuples as with +
            t,
            state.x,
            state.y,
            state.z,
            state.vx,
            state.vy,
            state.vz,
            state.roll,
            state.pitch,
            state.yaw,
            state.p,
            state.q,
            state.r,
            px,
            py,
            pz,
            vx,
            vy,
            vz,
            ax,
            ay,
            az,
            reference.yaw,
            reference.yaw_rate,
            *command_part,
            *motor_part,
            math.sqrt(ex * ex + ey * ey + ez * ez),
            sum(lyapunov.values()) if lyapunov else NAN,
            *lyapunov_part,
            *feasibility_part,
            *estimate_part,
            *map(errors.get, self.error_keys, self._nan_errors),
            *(self._nan_extra if extra is None else [float(v) for v in extra]),
        )

    def rows_of_columns(self, columns: Mapping[str, Any], count: int) -> np.ndarray:
        """Many rows at once, as :meth:`row` makes them one at a time: ``columns`` by name (each
        ``count`` floats; a numeric column not given is NaN), ``error`` and ``lyapunov`` derived
        as there. Returns (count, numeric columns)."""
        out = np.full((count, len(self.numeric_columns)), NAN)
        for i, name in enumerate(self.numeric_columns):
            if name in columns:
                out[:, i] = columns[name]
        ex, ey, ez = (np.asarray(columns[c]) - np.asarray(columns[f"{c}_ref"]) for c in ("x", "y", "z"))
        out[:, self.numeric_columns.index("error")] = np.sqrt(ex * ex + ey * ey + ez * ez)
        if self.lyapunov_keys:
            total = np.zeros(count)
            for key in self.lyapunov_keys:  # summed in the order of row()'s sum over the dict
                total = total + columns[f"V_{key}"]
            out[:, self.numeric_columns.index("lyapunov")] = total
        return out

    def format(self, segment: str, row: Sequence[float]) -> str:
        return self.row_format % (row[0], _csv_text(segment), *row[1:])


@functools.lru_cache(maxsize=256)  # a log has a handful of segment names, each on thousands of rows
def _csv_text(text: str) -> str:
    return text.replace(",", "_").replace("\n", " ").replace('"', "'")
