"""Watch a flight's MQTT topics, or send it a remote command.

    python tools/mqtt_monitor.py mqtt://127.0.0.1:1883                 # print everything
    python tools/mqtt_monitor.py mqtt://127.0.0.1:1883 --send hold     # command, print the ack

The topics are ``ROOT/<--system-id>/...``, ROOT the URL's path or ``quad-offboard`` (see README.md
"MQTT" for the topics and fields). Telemetry is shown one compact line per message; status, events and
acks in full. Exit 0; 1 if ``--send`` got no ack or a refusal within ``--timeout``; 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

import aiomqtt

from offboard.errors import InputError
from offboard.mqtt import COMMANDS, parse_mqtt_url


def telemetry_line(m: dict) -> str:
    def f(v, fmt="{:7.3f}"):
        return "   null" if v is None else fmt.format(v)

    err = m.get("position_error")
    return (f"#{m.get('seq')} t={f(m.get('t'), '{:8.3f}')} {m.get('phase', ''):<9s} {m.get('mode', ''):<12s} "
            f"{m.get('segment') or '-':<10s} pos=({f(m.get('x'))},{f(m.get('y'))},{f(m.get('z'))}) m "
            f"yaw={f(m.get('yaw'))} rad err={'-' if err is None else f'{err * 100:.1f} cm'} "
            f"dropped={m.get('dropped')}")


async def run(args) -> int:
    address = parse_mqtt_url(args.url)
    prefix = f"{address.root}/{args.system_id}"
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    async with aiomqtt.Client(address.host, address.port, **address.client_options()) as client:
        await client.subscribe(f"{prefix}/#", qos=1)
        if args.send:
            payload = {"command": args.send, "id": args.id or f"monitor-{int(time.time())}"}
            await client.publish(f"{prefix}/command", json.dumps(payload), qos=1)
        seen = 0
        messages = client.messages.__aiter__()
        while deadline is None or time.monotonic() < deadline:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                message = await asyncio.wait_for(messages.__anext__(), left)
            except asyncio.TimeoutError:
                break
            topic = str(message.topic)[len(prefix) + 1:]
            text = bytes(message.payload).decode(errors="replace")
            if topic == "telemetry" and not args.raw:
                try:
                    text = telemetry_line(json.loads(text))
                except (ValueError, AttributeError, TypeError):
                    pass
            print(f"{topic:<12s} {text}", flush=True)
            if args.send and topic == "command/ack":
                ack = json.loads(text)
                if ack.get("id") == payload["id"]:
                    return 0 if ack.get("result") == "accepted" else 1
            seen += 1
            if args.count and seen >= args.count:
                break
    return 1 if args.send else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url", help="mqtt[s]://HOST[:PORT][/ROOT]")
    parser.add_argument("--system-id", type=int, default=1, help="vehicle system id in the default prefix")
    parser.add_argument("--send", choices=[c for c in COMMANDS if c != "goto"], help="publish this command and wait for its ack")
    parser.add_argument("--id", help="command id echoed in the ack")
    parser.add_argument("--count", type=int, help="stop after N messages")
    parser.add_argument("--timeout", type=float, help="stop after S seconds (default: forever; 5 with --send)")
    parser.add_argument("--raw", action="store_true", help="print telemetry JSON as is")
    args = parser.parse_args(argv)
    if args.send and args.timeout is None:
        args.timeout = 5.0
    try:
        return asyncio.run(run(args))
    except InputError as error:
        print(f"mqtt_monitor: {error}", file=sys.stderr)
        return 2
    except aiomqtt.MqttError as error:
        print(f"mqtt_monitor: broker {args.url}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
