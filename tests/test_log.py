"""Flight log contract: CSV header and rows, summary.json content, incremental writer."""

import csv
import json
import math

import pytest

from offboard.control.base import Command
from offboard.log import REQUIRED_COLUMNS, FlightLog, FlightLogWriter
from offboard.model.state import State
from offboard.trajectory.base import ReferencePoint


def _fill(log, n=10):
    for k in range(n):
        segment = "hover" if k < n // 2 else "figure8"
        error = 0.1 if segment == "hover" else 0.3
        state = State(t=k * 0.004, x=error, y=0.0, z=2.0, roll=0.1, pitch=0.0, yaw=0.05)
        reference = ReferencePoint(position=(0.0, 0.0, 2.0), yaw=0.0)
        command = Command(thrust=20.2, torque=(0.01, 0.0, 0.0), lyapunov={"z": 0.5, "roll": 0.25})
        log.record(k * 0.004, segment, state, reference, command, motors=(0.6, 0.6, 0.6, 0.6))


def _check_files(directory):
    with open(directory / "flight.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert set(REQUIRED_COLUMNS) <= set(rows[0].keys())
    for name in ("torque_x", "motor_4", "lyapunov", "V_z", "V_roll", "error", "roll_cmd", "p_cmd"):
        assert name in rows[0]
    assert list(rows[0].keys())[:2] == ["t", "segment"]
    assert rows[0]["segment"] == "hover" and rows[-1]["segment"] == "figure8"
    assert float(rows[-1]["x"]) == pytest.approx(0.3) and float(rows[0]["thrust"]) == pytest.approx(20.2)
    assert float(rows[0]["lyapunov"]) == pytest.approx(0.75) and float(rows[0]["motor_2"]) == 0.6
    summary = json.loads((directory / "summary.json").read_text())
    assert summary["segments"]["hover"]["position_rmse"] == pytest.approx(0.1)
    assert summary["segments"]["figure8"]["position_max_error"] == pytest.approx(0.3)
    assert summary["overall"]["position_rmse"] == pytest.approx(math.sqrt((0.01 + 0.09) / 2))
    assert summary["segments"]["hover"]["samples"] == 5
    assert summary["segments"]["hover"]["yaw_rmse"] == pytest.approx(0.05)
    assert summary["overall"]["max_tilt"] == pytest.approx(0.1)
    return summary


def test_in_memory_log_writes_contract(tmp_path):
    log = FlightLog(motor_count=4, lyapunov_keys=("z", "roll"), meta={"mission": "test"})
    _fill(log)
    log.write(tmp_path)
    assert _check_files(tmp_path)["meta"] == {"mission": "test"}
    assert log.column("x")[-1] == pytest.approx(0.3) and log.column("segment")[0] == "hover"
    back = FlightLog.read(tmp_path)
    assert len(back) == 10 and back.column("V_roll")[3] == pytest.approx(0.25)
    assert back.summary()["segments"]["figure8"]["position_rmse"] == pytest.approx(0.3)


def test_incremental_writer_flushes_each_row_and_writes_summary_on_close(tmp_path):
    writer = FlightLogWriter(tmp_path, motor_count=4, meta={"mode": "attitude"})
    _fill(writer, 3)
    # flushed as it flies: the rows are on disk before close
    assert len((tmp_path / "flight.csv").read_text().splitlines()) == 4
    assert not (tmp_path / "summary.json").exists()
    _fill(writer, 10)
    writer.close(reason="done")
    writer.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        _fill(writer, 1)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["meta"] == {"mode": "attitude", "reason": "done"}
    assert summary["segments"]["hover"]["samples"] == 1 + 5


def test_writer_in_with_block_closes_on_exception(tmp_path):
    with pytest.raises(RuntimeError), FlightLogWriter(tmp_path, lyapunov_keys=("z", "roll")) as writer:
        _fill(writer, 10)
        raise RuntimeError("link lost")
    _check_files(tmp_path)


def test_unknown_motors_and_command_are_nan(tmp_path):
    log = FlightLog(motor_count=4)
    log.record(0.0, "hover", State(z=1.0), ReferencePoint(position=(0, 0, 1)))
    log.write(tmp_path)
    row = next(csv.DictReader((tmp_path / "flight.csv").read_text().splitlines()))
    assert math.isnan(float(row["motor_1"])) and math.isnan(float(row["thrust"])) and float(row["error"]) == 0


def test_rows_made_at_once_write_the_same_files_as_rows_recorded_one_by_one(tmp_path):
    recorded = FlightLog(motor_count=4, lyapunov_keys=("z", "roll"))
    _fill(recorded)
    at_once = FlightLog(motor_count=4, lyapunov_keys=("z", "roll"))
    at_once.extend(recorded.array(), recorded.segments)
    twice = FlightLog(motor_count=4, lyapunov_keys=("z", "roll"))
    twice.extend(recorded.array()[:3], recorded.segments[:3])
    twice.extend(recorded.array()[3:], recorded.segments[3:])
    for name, log in (("recorded", recorded), ("at_once", at_once), ("twice", twice)):
        log.write(tmp_path / name)
    for name in ("at_once", "twice"):
        for file in ("flight.csv", "summary.json"):
            assert (tmp_path / name / file).read_text() == (tmp_path / "recorded" / file).read_text(), (name, file)
    _check_files(tmp_path / "at_once")
