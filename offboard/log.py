"""Flight logs: ``DIR/flight.csv`` (one row per control step) and ``DIR/summary.json``.

The contract (public; scripts rely on it). ``flight.csv`` has a header row; ENU/FLU, SI units,
radians; ``segment`` is the mission segment's name (``takeoff``, ``figure8``, ``land``...):

    t, segment,
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r           state (as the controller saw it)
    x_ref, y_ref, z_ref, vx_ref, vy_ref, vz_ref,              reference
    ax_ref, ay_ref, az_ref, yaw_ref, yaw_rate_ref,
    thrust, torque_x, torque_y, torque_z,                     command: collective [N], torques [N m]
    roll_cmd, pitch_cmd, yaw_cmd, p_cmd, q_cmd, r_cmd,        command: attitude and body-rate targets
    motor_1 .. motor_n,                                       normalised motor commands (nan if unknown)
    error,                                                    |position - reference| [m]
    lyapunov, V_<channel> ...                                 Lyapunov total and per channel
    feasible,                                                 1 if the rotors give the law's request, else 0
    given_up_thrust, given_up_torque_x .. _z,                 requested - commanded [N, N m]
    mass_est, drag_est_x .. _z, force_est_x .. _z,            the law's online estimates [kg, N/(m/s), N]
    E_<name> ...                                              labelled error norms (laws without a V)
    <extra columns>                                           whatever the writer was given

``summary.json``::

    {"segments": {NAME: STATS, ...}, "overall": STATS, "meta": {...}}
    STATS = {"samples", "duration" [s], "position_rmse" [m], "position_max_error" [m],
             "axis_rmse" [m, m, m], "yaw_rmse" [rad], "max_tilt" [rad]}

Two writers share the row layout: ``FlightLog`` keeps rows in memory (the simulator) and
writes both files at once; ``FlightLogWriter`` streams rows to disk as it flies (the offboard
client), flushing every row by default, and writes ``summary.json`` on ``close()`` (also from
``with`` blocks and ``__del__``, so every exit path leaves a complete log). The row path is
plain floats and one ``%``-format per row, no numpy; a compiled loop's rows come at once from its
arrays (``LogLayout.rows_of_columns``, ``FlightLog.extend``).
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from offboard.log_layout import (
    COMMAND_COLUMNS,
    CSV_NAME,
    ESTIMATE_COLUMNS,
    FEASIBILITY_COLUMNS,
    NAN,
    REFERENCE_COLUMNS,
    REQUIRED_COLUMNS,
    STATE_COLUMNS,
    SUMMARY_NAME,
    LogLayout,
)
from offboard.log_summary import ErrorStats, json_safe, write_summary

__all__ = [
    "COMMAND_COLUMNS",
    "CSV_NAME",
    "ESTIMATE_COLUMNS",
    "FEASIBILITY_COLUMNS",
    "REFERENCE_COLUMNS",
    "REQUIRED_COLUMNS",
    "STATE_COLUMNS",
    "SUMMARY_NAME",
    "ErrorStats",
    "FlightLog",
    "FlightLogWriter",
    "LogLayout",
    "json_safe",
    "write_summary",
]


class FlightLog:
    """An in-memory flight log (the simulator's): ``record`` per control step, ``write(dir)``."""

    def __init__(
        self,
        motor_count: int = 4,
        lyapunov_keys: Iterable[str] = (),
        extra_columns: Iterable[str] = (),
        meta: dict | None = None,
        error_keys: Iterable[str] = (),
    ):
        self.layout = LogLayout(motor_count, lyapunov_keys, extra_columns, error_keys)
        self.meta = dict(meta or {})
        self._rows: list[tuple[float, ...]] = []
        self._block: np.ndarray | None = None  # rows made at once, turned into tuples when asked for
        self._stats: tuple[int, ErrorStats] | None = None
        self.segments: list[str] = []
        self._array: np.ndarray | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        return self.layout.columns

    @property
    def rows(self) -> list[tuple[float, ...]]:
        """The numeric rows, one tuple per control step (``layout.numeric_columns``)."""
        if self._block is not None:
            self._rows.extend(map(tuple, self._block.tolist()))
            self._block = None
        return self._rows

    def record(self, t, segment, state, reference, command=None, motors=None, extra=None) -> None:
        self.rows.append(self.layout.row(t, state, reference, command, motors, extra))
        self.segments.append(segment)
        self._array = None

    def extend(self, rows: np.ndarray, segments: Sequence[str]) -> None:
        """Rows made at once (``layout.rows_of_columns``), in order after those recorded."""
        if not self._rows and self._block is None:
            # a simulation's whole log: kept as the array until something asks for its rows
            self._block = self._array = np.array(rows, dtype=float)
        else:
            self.rows.extend(map(tuple, rows.tolist()))
            self._array = None
        self.segments.extend(segments)

    def _every_row(self) -> Iterable[Sequence[float]]:
        """The rows in order, a block's as lists: for reading them once without keeping tuples."""
        if self._block is None:
            return self._rows
        return itertools.chain(self._rows, self._block.tolist())

    def __len__(self) -> int:
        return len(self._rows) + (0 if self._block is None else len(self._block))

    def array(self) -> np.ndarray:
        """All numeric columns as an (n_rows, n_numeric) float array (``layout.numeric_columns``)."""
        if self._array is None:
            width = len(self.layout.numeric_columns)
            self._array = np.array(self.rows, dtype=float).reshape(-1, width)
        return self._array

    def column(self, name: str):
        """A column as a float array (``segment``: a list of names)."""
        if name == "segment":
            return list(self.segments)
        return self.array()[:, self.layout.numeric_columns.index(name)]

    def segment_mask(self, segment: str) -> np.ndarray:
        return np.array([s == segment for s in self.segments], dtype=bool)

    def summary(self) -> dict:
        # the statistics are kept for the rows they were taken over (write() and its caller both ask)
        if self._stats is None or self._stats[0] != len(self):
            stats = ErrorStats()
            for segment, row in zip(self.segments, self._every_row(), strict=True):
                stats.add(segment, row)
            self._stats = (len(self), stats)
        return self._stats[1].summary(self.meta)

    def write(self, directory: str | Path) -> Path:
        """Write ``DIR/flight.csv`` and ``DIR/summary.json``; returns the directory."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        layout = self.layout
        with open(directory / CSV_NAME, "w", newline="") as out:
            out.write(",".join(layout.columns) + "\n")
            out.writelines(layout.format(s, r) for s, r in zip(self.segments, self._every_row(), strict=True))
        write_summary(directory, self.summary())
        return directory

    write_csv = write

    @classmethod
    def read(cls, directory: str | Path) -> FlightLog:
        """Read a ``flight.csv`` back (any writer's; columns as in its header)."""
        path = Path(directory) / CSV_NAME
        with open(path, newline="") as source:
            reader = csv.reader(source)
            try:
                header = next(reader)
            except StopIteration:
                raise ValueError(f"{path}: empty log") from None
            if "segment" not in header or "t" not in header:
                raise ValueError(f"{path}: not a flight log (no t/segment columns)")
            seg_index = header.index("segment")
            numeric = [c for c in header if c != "segment"]
            motors = sum(1 for c in numeric if c.startswith("motor_"))
            lyapunov = [c[2:] for c in numeric if c.startswith("V_")]
            errors = [c[2:] for c in numeric if c.startswith("E_")]
            log = cls(motor_count=motors, lyapunov_keys=lyapunov, error_keys=errors)
            known = set(log.layout.numeric_columns)
            log.layout = LogLayout(motors, lyapunov, [c for c in numeric if c not in known], errors)
            order = [numeric.index(c) if c in numeric else None for c in log.layout.numeric_columns]
            for fields in reader:
                if not fields:
                    continue
                segment = fields[seg_index]
                values = [float(v) if v != "" else NAN for i, v in enumerate(fields) if i != seg_index]
                log.rows.append(tuple(values[i] if i is not None else NAN for i in order))
                log.segments.append(segment)
        summary_path = Path(directory) / SUMMARY_NAME
        if summary_path.is_file():
            log.meta = json.loads(summary_path.read_text()).get("meta", {})
        return log


class FlightLogWriter:
    """A flight log written row by row as it flies (the offboard client's).

    ``lyapunov_keys=None`` takes them (and the error-norm keys) from the first command recorded
    (the header is written with the first row). ``flush_every=1`` flushes each row, so a crash loses nothing;
    ``close()`` (idempotent; also on ``with`` exit and garbage collection) flushes and writes
    ``summary.json``, returning the summary.
    """

    def __init__(
        self,
        directory: str | Path,
        motor_count: int = 4,
        lyapunov_keys: Iterable[str] | None = None,
        extra_columns: Iterable[str] = (),
        meta: dict | None = None,
        flush_every: int = 1,
    ):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.meta = dict(meta or {})
        self._motor_count, self._extra = motor_count, tuple(extra_columns)
        self.layout: LogLayout | None = None
        if lyapunov_keys is not None:
            self.layout = LogLayout(motor_count, lyapunov_keys, self._extra)
        self._file: TextIO | None = open(self.directory / CSV_NAME, "w", newline="")  # noqa: SIM115 - closed by close()
        self._stats = ErrorStats()
        self._flush_every = max(int(flush_every), 1)
        self._pending = 0
        self.rows_written = 0
        self.summary: dict | None = None
        if self.layout is not None:
            self._write_header()

    def _write_header(self) -> None:
        assert self._file is not None and self.layout is not None
        self._file.write(",".join(self.layout.columns) + "\n")
        self._file.flush()

    def record(self, t, segment, state, reference, command=None, motors=None, extra=None) -> None:
        if self._file is None:
            raise ValueError(f"{self.directory / CSV_NAME}: log already closed")
        if self.layout is None:
            keys = tuple(command.lyapunov) if command is not None else ()
            error_keys = tuple(command.error_norms) if command is not None else ()
            self.layout = LogLayout(self._motor_count, keys, self._extra, error_keys)
            self._write_header()
        row = self.layout.row(t, state, reference, command, motors, extra)
        self._file.write(self.layout.format(segment, row))
        self._stats.add(segment, row)
        self.rows_written += 1
        self._pending += 1
        if self._pending >= self._flush_every:
            self._file.flush()
            self._pending = 0

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def statistics(self) -> dict:
        """The error statistics of the rows so far, in summary.json's layout (while still flying)."""
        return self._stats.summary(self.meta)

    def close(self, **meta) -> dict:
        """Flush, close ``flight.csv`` and write ``summary.json`` (``meta`` is merged in)."""
        if self._file is None:
            assert self.summary is not None  # the first close() wrote it
            return self.summary
        self.meta.update(meta)
        try:
            if self.layout is None:
                self.layout = LogLayout(self._motor_count, (), self._extra)
                self._write_header()
            self._file.flush()
        finally:
            self._file.close()
            self._file = None
            self.summary = self._stats.summary(self.meta)
            write_summary(self.directory, self.summary)
        return self.summary

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        with contextlib.suppress(Exception):
            self.close()
