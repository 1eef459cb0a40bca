"""`quad-offboard fly` refuses bad input with exit 2 before opening a socket or a log."""

from __future__ import annotations

import pytest

from offboard.cli import main


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["no_such_mission"], "no_such_mission"),
        (["hover", "--connect", "ftp://127.0.0.1:5760"], "unsupported scheme"),
        (["hover", "--connect", "serial://ttyUSB0:57600"], "neither a path"),
        (["hover", "--connect", "serial:///dev/ttyUSB0:5"], "baud rate 5 out of range"),
        (["hover", "--connect", "udpin://127.0.0.1:notaport"], "not a number"),
        (["hover", "--controller", "pd"], "unknown controller 'pd'"),
        (["hover", "--vehicle", "no_such_vehicle"], "no_such_vehicle"),
        (["hover", "--speed", "0"], "--speed"),
        (["hover", "--speed", "nan"], "--speed"),
        (["hover", "--speed", "5e-324"], "--speed 4.94066e-324: expected a factor in [0.01, 1000]"),
        (["hover", "--connect", "udpin://127.0.0.1:14540", "--speed", "5"], "mock vehicle only"),
        # fleets
        (["hover", "--vehicles", "0"], "--vehicles 0: expected 1..16"),
        (["hover", "--vehicles", "17"], "--vehicles 17"),
        (["hover", "--vehicles", "2", "--connect", "udpin://127.0.0.1:14540"], "repeat --connect URL --sysid K"),
        (["hover", "--vehicles", "2", "--sysid", "3"], "no --sysid with it"),
        (["hover", "--vehicles", "2", "--spacing", "-1"], "--spacing"),
        (["hover", "--sysid", "1", "--sysid", "2"], "--sysid given 2 times"),
        (
            ["hover", "--connect", "udpin://127.0.0.1:14540", "--connect", "udpin://127.0.0.1:14541", "--sysid", "1"],
            "2 --connect URLs need as many --sysid",
        ),
        (
            [
                "hover",
                "--connect",
                "udpin://127.0.0.1:14540",
                "--sysid",
                "1",
                "--connect",
                "udpin://127.0.0.1:14540",
                "--sysid",
                "2",
            ],
            "--connect udpin://127.0.0.1:14540 given twice",
        ),
        (
            [
                "hover",
                "--connect",
                "udpin://127.0.0.1:14540",
                "--sysid",
                "3",
                "--connect",
                "udpin://127.0.0.1:14541",
                "--sysid",
                "3",
            ],
            "--sysid 3 given twice",
        ),
        (
            [
                "hover",
                "--connect",
                "udpin://127.0.0.1:14540",
                "--sysid",
                "1",
                "--connect",
                "bogus://h:1",
                "--sysid",
                "2",
            ],
            "unsupported scheme",
        ),
        (["hover", "--vehicles", "2", "--mqtt", "mqtts://h?cert=/no/such.pem"], "does not exist"),
    ],
)
def test_bad_input_exits_2_before_anything(tmp_path, capsys, argv, fragment):
    log_dir = tmp_path / "logs"
    assert main(["fly", *argv, "--log-dir", str(log_dir)]) == 2
    assert fragment in capsys.readouterr().err
    assert not log_dir.exists()


def test_missing_serial_device_exits_2(tmp_path, capsys):
    device = tmp_path / "ttyNONE"
    assert main(["fly", "hover", "--connect", f"serial://{device}:57600", "--log-dir", str(tmp_path / "logs")]) == 2
    assert f"serial device {device}: cannot open at 57600 baud" in capsys.readouterr().err


def test_unreadable_tls_files_exit_2_before_flying(tmp_path, capsys):
    junk = tmp_path / "ca.pem"
    junk.write_text("not a certificate")
    log_dir = tmp_path / "logs"
    assert main(["fly", "hover", "--mqtt", f"mqtts://127.0.0.1:8883?ca={junk}", "--log-dir", str(log_dir)]) == 2
    assert "TLS files" in capsys.readouterr().err and not log_dir.exists()


def test_bad_mission_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller: backstepping\nsegments:\n  - {type: hover, duration: -1}\n")
    assert main(["fly", str(bad), "--log-dir", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "duration" in err


def test_bad_setpoint_choice_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["fly", "hover", "--setpoint", "velocity"])
    assert exit_.value.code == 2
