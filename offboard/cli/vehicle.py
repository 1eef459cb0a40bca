"""``quad-offboard vehicle``: run the PX4-like mock vehicle until interrupted.

Prints one plain line per mode change, arming, disarming, failsafe, takeoff and landing
(vehicle time first), and exits 0 on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import sys

from offboard.cli import freeze_startup_heap
from offboard.errors import InputError

PX4_API_BIND_PORT = 14580  # PX4 SITL instance 0 listens here for the API link
PX4_GCS_BIND_PORT = 18570


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"--home {text!r}: expected LAT,LON,ALT in degrees, degrees, metres")
    latitude, longitude, altitude = values
    return latitude, longitude, altitude


def _parameter(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {text!r}: expected NAME=NUMBER") from None


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "vehicle",
        help="run the PX4-like mock MAVLink vehicle",
        description="Run the PX4-like mock vehicle over MAVLink (UDP, and a serial port or TCP) until interrupted.",
    )
    parser.add_argument(
        "--vehicle", default="x500", metavar="PRESET|FILE", help="preset name or YAML file (default x500)"
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="N",
        help="times faster than real time, 0.01 to 1000; 0 = as fast as possible (default 1)",
    )
    parser.add_argument(
        "--home",
        type=_home,
        default=None,
        metavar="LAT,LON,ALT",
        help="home latitude, longitude [deg] and altitude AMSL [m]",
    )
    parser.add_argument(
        "--sysid",
        type=int,
        default=1,
        metavar="N",
        help="MAVLink system id of the vehicle, 1..250 (default 1; a fleet gives each its own)",
    )
    parser.add_argument(
        "--api-port", type=int, default=14540, help="UDP port the API link sends to (default 14540; 0 disables it)"
    )
    parser.add_argument(
        "--gcs-port", type=int, default=14550, help="UDP port the GCS link sends to (default 14550; 0 disables it)"
    )
    parser.add_argument("--api-address", default="127.0.0.1", help="address the API link sends to")
    parser.add_argument("--gcs-address", default="127.0.0.1", help="address the GCS link sends to")
    parser.add_argument("--bind", default="127.0.0.1", help="local address to listen on (0.0.0.0 for other machines)")
    parser.add_argument(
        "--api-bind-port",
        type=int,
        default=None,
        help=f"local port of the API link (default {PX4_API_BIND_PORT} if free, else any)",
    )
    parser.add_argument(
        "--gcs-bind-port",
        type=int,
        default=None,
        help=f"local port of the GCS link (default {PX4_GCS_BIND_PORT} if free, else any)",
    )
    parser.add_argument(
        "--serial",
        metavar="DEVICE[:BAUD]",
        help="also serve a serial port (/dev/ttyUSB0, COM3; default 921600 baud), as PX4's TELEM2",
    )
    parser.add_argument(
        "--tcp",
        type=int,
        metavar="PORT",
        help="also serve TCP connections on --bind:PORT (0: any free port), as a MAVLink router",
    )
    parser.add_argument(
        "--param",
        type=_parameter,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a vehicle parameter at start (repeatable), e.g. COM_OBL_RC_ACT=4",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: 32 raw key bytes or a passphrase (SHA-256, as MAVProxy); "
        "the file must not be accessible by group or others",
    )
    parser.add_argument(
        "--require-signing",
        action="store_true",
        help="refuse unsigned packets too (wrongly signed and replayed ones always are)",
    )
    parser.add_argument(
        "--faults",
        metavar="MAPPING|FILE",
        help="inject faults: a YAML/JSON mapping, or a file holding one, with the keys of a "
        "mission's faults: section, e.g. '{motor: {rotor: 1, efficiency: 0.7, start: 5}}'",
    )
    parser.add_argument(
        "--packet-loss",
        type=float,
        metavar="FRACTION",
        help="lose this fraction of the datagrams in each direction (faults.packet_loss)",
    )
    parser.add_argument(
        "--latency", type=float, metavar="S", help="delay every datagram by S vehicle seconds each way (faults.latency)"
    )
    parser.add_argument("--jitter", type=float, metavar="S", help="spread the delay uniformly by +-S (faults.jitter)")
    parser.add_argument(
        "--estimator",
        metavar="ideal|px4_sih|FILE",
        default=None,
        help="what the telemetry reports: ideal (default, the exact state), px4_sih (PX4 EKF2 "
        "on SIH: 125 Hz, noise, wandering biases; the px4_sih preset's estimator section) "
        "or an estimator YAML file",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the estimator model and the turbulence")
    parser.add_argument(
        "--wind",
        metavar="VE,VN,VU|MAPPING",
        help="steady wind, ENU air velocity [m/s] (or a mapping as a mission's wind section)",
    )
    parser.add_argument(
        "--turbulence",
        choices=("none", "light", "moderate", "severe"),
        help="Dryden turbulence (MIL-F-8785C intensity) on top of the wind",
    )
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(func=run)


def _port_free(address: str, port: int) -> bool:
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((address, port))
        return True
    except OSError:
        return False
    finally:
        sock.close()


MAX_FAULTS_TEXT = 16384


def fault_spec(args: argparse.Namespace):
    """The FaultSpec of --faults and the shortcuts (which override its keys), or None."""
    import yaml

    from offboard.faults import fault_spec_from_mapping

    data: dict = {}
    if args.faults:
        text = args.faults
        if os.path.isfile(text):
            if os.path.getsize(text) > MAX_FAULTS_TEXT:
                raise InputError(f"--faults {text}: larger than {MAX_FAULTS_TEXT} bytes")
            with open(text, encoding="utf-8", errors="replace") as file:
                text = file.read()
        elif len(text) > MAX_FAULTS_TEXT:
            raise InputError(f"--faults: longer than {MAX_FAULTS_TEXT} characters")
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise InputError(f"--faults: not a YAML mapping ({str(error).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(f"--faults: expected a mapping of fault keys, got {type(data).__name__}")
    for key in ("packet_loss", "latency", "jitter"):
        value = getattr(args, key)
        if value is not None:
            data[key] = value
    if not data:
        return None
    return fault_spec_from_mapping(data, "--faults" if args.faults else "faults")


def run(args: argparse.Namespace) -> int:
    from offboard.model.wind import parse_wind
    from offboard.signing import load_signing_key
    from offboard.vehicle.server import DEFAULT_HOME, VehicleConfig, serve_forever

    def bind_port(explicit, px4_default):
        if explicit is not None:
            return explicit
        return px4_default if _port_free(args.bind, px4_default) else 0

    config = VehicleConfig(
        vehicle=args.vehicle,
        speed=args.speed,
        home=args.home or DEFAULT_HOME,
        api_address=args.api_address,
        api_port=args.api_port,
        gcs_address=args.gcs_address,
        gcs_port=args.gcs_port,
        bind_address=args.bind,
        api_bind_port=bind_port(args.api_bind_port, PX4_API_BIND_PORT) if args.api_port else 0,
        gcs_bind_port=bind_port(args.gcs_bind_port, PX4_GCS_BIND_PORT) if args.gcs_port else 0,
        parameters={"MAV_SYS_ID": float(args.sysid), **dict(args.param)},
        system_id=args.sysid,
        signing_key=load_signing_key(args.signing_key) if args.signing_key else None,
        require_signing=args.require_signing,
        faults=fault_spec(args),
        estimator=args.estimator,
        seed=args.seed,
        wind=parse_wind(args.wind, args.turbulence),
        serial=args.serial,
        tcp_port=args.tcp,
    )
    if not config.api_port and not config.gcs_port and config.serial is None and config.tcp_port is None:
        raise InputError("--api-port 0 and --gcs-port 0 without --serial or --tcp: the vehicle needs at least one link")

    def say(text: str) -> None:
        if not args.quiet:
            print(text, flush=True)

    def on_event(event) -> None:
        if event.kind in ("mode", "armed", "disarmed", "failsafe", "takeoff", "landed", "denied", "link"):
            say(f"t={event.t:9.3f}  {event.text}")

    def on_ready(server) -> None:
        links = []
        for link in server.links:
            if link.stream:
                links.append(link.describe())
                continue
            local = link.sock.getsockname()
            links.append(f"{link.name} {local[0]}:{local[1]} -> {link.default_peer[0]}:{link.default_peer[1]}")
        if server.tcp_local_port is not None:
            links.append(f"tcp server {config.bind_address}:{server.tcp_local_port}")
        speed = "as fast as possible" if config.speed == 0 else f"{config.speed:g}x real time"
        lat, lon, alt = config.home
        signing = "off"
        if config.signing_key is not None:
            signing = "required" if config.require_signing else "on (unsigned accepted)"
        faults = config.faults.model_dump(exclude_defaults=True) if config.faults is not None else None
        say(
            f"mock vehicle {server.params.name} (PX4, system {server.system_id}): {'; '.join(links)}; "
            f"{speed}; home {lat:.7f},{lon:.7f},{alt:.1f}; signing {signing}" + (f"; faults {faults}" if faults else "")
        )
        servers.append(server)

    servers: list = []
    freeze_startup_heap()
    serve_forever(config, on_event, on_ready)
    say("mock vehicle stopped" + (f"; link: {servers[0].link_summary()}" if servers else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m offboard.vehicle ...``: the same command without the dispatcher."""
    from offboard.cli import main as cli_main

    return cli_main(["vehicle", *(argv if argv is not None else sys.argv[1:])])
