"""The simulate, check and plot commands: exit codes, messages without tracebacks, log files."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.log import REQUIRED_COLUMNS

GOOD = """
takeoff_altitude: 1.0
segments:
  - {type: hover, duration: 1.0}
land: {speed: 1.0}
"""

BAD = {
    "missing_field": ("takeoff_altitude: 1.0\n", "segments: Field required"),
    "wrong_type": (GOOD + "control_rate_hz: [250]\n", "control_rate_hz: Input should be a valid number"),
    "unknown_controller": (GOOD + "controller: mpc\n", "controller: Input should be 'backstepping'"),
    "negative_duration": (
        "segments:\n  - {type: hover, duration: -2}\n",
        "segments[0] (hover).duration: Input should be greater than 0",
    ),
    "unknown_segment": ("segments:\n  - {type: loop, duration: 2}\n", "Input tag 'loop' found using 'type'"),
    "unknown_vehicle_file": (
        "vehicle: frames/missing.yaml\n" + GOOD,
        "vehicle: vehicle 'frames/missing.yaml': no such preset or file",
    ),
    "bad_gain": (GOOD + "gains: {no_such_gain: 1}\n", "gains:"),
}


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_bad_missions_exit_2_with_their_own_message(tmp_path, capsys, case, command):
    text, expected = BAD[case]
    if case == "bad_gain" and command == "simulate":
        expected = "no_such_gain"
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    code = main(
        [command, str(path), "--log-dir", str(tmp_path / "log")] if command == "simulate" else [command, str(path)]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err and str(path) in err or (case == "bad_gain" and expected in err), err
    assert "Traceback" not in err and f"quad-offboard {command}: error:" in err
    assert not (tmp_path / "log").exists()  # refused before flying


def test_each_bad_mission_has_a_different_message(tmp_path, capsys):
    messages = set()
    for text, _ in BAD.values():
        path = tmp_path / "m.yaml"
        path.write_text(text)
        assert main(["check", str(path)]) == 2
        messages.add(capsys.readouterr().err)
    assert len(messages) == len(BAD)


@pytest.mark.slow
def test_bad_mission_as_a_subprocess_exits_2_without_traceback(tmp_path):
    path = tmp_path / "neg.yaml"
    path.write_text(BAD["negative_duration"][0])
    script = Path(sys.executable).with_name("quad-offboard")
    command = (
        [str(script)]
        if script.is_file()
        else [sys.executable, "-c", "import sys; from offboard.cli import main; sys.exit(main())"]
    )
    result = subprocess.run(
        command + ["simulate", str(path)], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert result.returncode == 2, result.stderr
    assert "segments[0] (hover).duration" in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_unknown_mission_name_and_missing_log_dir(tmp_path, capsys):
    assert main(["check", "no_such_mission"]) == 2
    assert "no such bundled mission or file" in capsys.readouterr().err
    assert main(["plot", str(tmp_path)]) == 2
    assert "no flight.csv" in capsys.readouterr().err


def test_check_summarises_a_bundled_mission(capsys):
    assert main(["check", "figure8"]) == 0
    out = capsys.readouterr().out
    assert "figure8_lead_in" in out and "hover thrust 59 %" in out and out.strip().endswith("ok")


@pytest.mark.slow
def test_simulate_writes_the_log_contract_and_plots(tmp_path, capsys):
    mission = tmp_path / "short.yaml"
    mission.write_text(GOOD)
    log_dir = tmp_path / "log"
    assert main(["simulate", str(mission), "--controller", "sliding_mode", "--log-dir", str(log_dir), "--plot"]) == 0
    out = capsys.readouterr().out
    assert "hover" in out and "rmse" in out and "x real time" in out  # plain lines: not a TTY
    with open(log_dir / "flight.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert set(REQUIRED_COLUMNS) <= set(reader.fieldnames)
    assert {r["segment"] for r in rows} == {"takeoff", "hover", "land"}
    summary = json.loads((log_dir / "summary.json").read_text())
    assert summary["meta"]["controller"] == "sliding_mode"
    assert summary["segments"]["hover"]["position_rmse"] < 0.01
    for png in ("path.png", "errors.png", "attitude.png", "thrust.png", "lyapunov.png"):
        assert (log_dir / png).stat().st_size > 10_000
    # plot on its own, into another directory
    assert main(["plot", str(log_dir), "--out", str(tmp_path / "png")]) == 0
    assert len(list((tmp_path / "png").glob("*.png"))) == 5


def test_simulate_with_wind_and_noise(tmp_path, capsys):
    mission = tmp_path / "short.yaml"
    mission.write_text(GOOD)
    assert (
        main(["simulate", str(mission), "--wind", "0,3,0", "--noise", "--seed", "3", "--log-dir", str(tmp_path / "w")])
        == 0
    )
    meta = json.loads((tmp_path / "w" / "summary.json").read_text())["meta"]
    assert meta["wind"]["velocity"] == [0.0, 3.0, 0.0] and meta["sensor_noise"] is not None and meta["seed"] == 3
    assert main(["simulate", str(mission), "--wind", "3,0"]) == 2
    assert "--wind '3,0': expected three numbers" in capsys.readouterr().err


def test_simulate_default_log_dir_and_vehicle_override(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mission = tmp_path / "short.yaml"
    mission.write_text(GOOD)
    assert main(["simulate", str(mission), "--vehicle", "px4_sih"]) == 0
    (log_dir,) = (tmp_path / "logs").iterdir()
    assert log_dir.name.startswith("short-")
    assert json.loads((log_dir / "summary.json").read_text())["meta"]["vehicle"] == "px4_sih"
    assert main(["simulate", str(mission), "--vehicle", "nope.yaml"]) == 2
    assert "vehicle 'nope.yaml'" in capsys.readouterr().err
