"""The MQTT bridge against a real broker (mosquitto, or amqtt where it is missing) and
third-party peers (paho-mqtt): topics, payloads, retained status and last will, commands, and
a broker that is down, comes up later or goes away, while offer() keeps returning at once."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mqtt_brokers import Broker, Peer, publish_once, read_retained

from offboard.errors import InputError
from offboard.model.state import State
from offboard.mqtt import (
    COMMANDS,
    SCHEMA_VERSION,
    TELEMETRY_FIELDS,
    MqttAddress,
    MqttBridge,
    RemoteCommand,
    TelemetrySample,
    parse_command,
    parse_mqtt_url,
)
from offboard.trajectory.base import ReferencePoint

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(30)  # every wait below is bounded; this is the backstop


@pytest.fixture
def broker(tmp_path):
    b = Broker(tmp_path).start()
    yield b
    b.stop()


@pytest.fixture
def peer_factory():
    peers = []

    def make(port, topic):
        peers.append(Peer(port, topic))
        return peers[-1]

    yield make
    for p in peers:
        p.close()


def sample(t: float = 1.0, **kw) -> TelemetrySample:
    state = State(
        t=t, x=1.0, y=-2.0, z=3.0, vx=0.1, vy=0.2, vz=-0.3, roll=0.01, pitch=-0.02, yaw=1.5, p=0.4, q=-0.5, r=0.6
    )
    ref = ReferencePoint(position=(1.1, -2.0, 3.0), velocity=(0.0, 0.0, 0.0), yaw=1.4)
    fields = dict(
        segment="circle",
        reference=ref,
        mission_time=t - 0.5,
        position_error=0.1,
        phase="flying",
        mode="OFFBOARD",
        armed=True,
        link_age=0.004,
        missed_deadlines=2,
    )
    fields.update(kw)
    return TelemetrySample(state=state, **fields)


def assert_never_blocked(durations: list[float], what: str) -> None:
    """offer() takes microseconds. The bounds allow for preemption on a loaded 2-core machine
    (the median is immune to it), but not for a wait on a socket (>= 300 ms here)."""
    ordered = sorted(durations)
    median = ordered[len(ordered) // 2]
    assert median < 0.2e-3 and ordered[-1] < 0.1, (
        f"{what}: offer() median {median * 1e3:.3f} ms, max {ordered[-1] * 1e3:.2f} ms over {len(ordered)} calls"
    )


async def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not within {timeout} s")
        await asyncio.sleep(0.01)


# ---------------------------------------------------------------------------- pure parts
def test_url_forms_and_bad_urls_name_the_url():
    env: dict = {}
    assert parse_mqtt_url("mqtt://127.0.0.1:1884", env) == MqttAddress("127.0.0.1", 1884, None)
    assert parse_mqtt_url("mqtt://broker.local", env) == MqttAddress("broker.local", 1883, None)
    assert parse_mqtt_url("mqtt://[::1]:2000/lab/quad7", env) == MqttAddress("::1", 2000, "lab/quad7")
    for bad, why in [
        ("127.0.0.1:1883", "expected mqtt://"),
        ("ws://h:1", "unsupported scheme"),
        ("mqtt://:1883", "no host"),
        ("mqtt://h:abc", "not a number"),
        ("mqtt://h:70000", "out of range"),
        ("mqtt://h:1/a/#", "wildcards"),
        ("mqtt://::1:5", "brackets"),
    ]:
        with pytest.raises(InputError, match=why) as info:
            parse_mqtt_url(bad, env)
        assert repr(bad) in str(info.value)
    with pytest.raises(InputError, match="prefix"):
        MqttBridge("mqtt://127.0.0.1:1", prefix="a/+/b")


def test_credentials_and_tls_files_from_the_url_or_the_environment(tmp_path):
    ca = tmp_path / "ca.pem"
    ca.write_text("not read until connecting")
    url = f"mqtts://pilot:s%40cret@broker.lab/fleet?ca={ca}"
    address = parse_mqtt_url(url, {})
    assert (address.tls, address.port, address.username, address.password, address.ca_file, address.root) == (
        True,
        8883,
        "pilot",
        "s@cret",
        str(ca),
        "fleet",
    )
    assert "s@cret" not in str(address) and "s@cret" not in repr(address)
    env = {"QUAD_OFFBOARD_MQTT_USERNAME": "ops", "QUAD_OFFBOARD_MQTT_PASSWORD": "pw", "QUAD_OFFBOARD_MQTT_CA": str(ca)}
    from_env = parse_mqtt_url("mqtts://broker.lab:9000", env)
    assert (from_env.username, from_env.password, from_env.ca_file, from_env.port) == ("ops", "pw", str(ca), 9000)
    assert parse_mqtt_url("mqtt://u:url@h", env).password == "url"  # the URL wins
    for bad, why in [
        (f"mqtt://h?ca={ca}", "need mqtts://"),
        ("mqtts://h?ca=/no/such/ca.pem", "does not exist"),
        (f"mqtts://h?pin={ca}", "unknown query key 'pin'"),
        (f"mqtts://h?key={ca}", "needs its certificate"),
        ("mqtt://:hunter2@h", "empty user name"),
    ]:
        with pytest.raises(InputError, match=why) as info:
            parse_mqtt_url(bad, {})
        assert "hunter2" not in str(info.value)
    with pytest.raises(InputError, match="without a user name"):
        parse_mqtt_url("mqtt://h", {"QUAD_OFFBOARD_MQTT_PASSWORD": "pw"})


def test_command_validation_names_the_field():
    assert parse_command(b'{"command": "land", "id": "7"}').command == "land"
    goto = parse_command(b'{"command": "goto", "position": [1, -2.5, 3], "sysid": 4, "schema": 2}')
    assert (goto.command, goto.position, goto.sysid) == ("goto", (1.0, -2.5, 3.0), 4)
    for payload, fragment in [
        (b"not json", "not JSON"),
        (b"[1]", "JSON list"),
        (b"{}", "'command': missing"),
        (b'{"command": "flip"}', "'command'"),
        (b'{"command": 3}', "'command'"),
        (b'{"command": "hold", "speed": 2}', "'speed': unknown field"),
        (b'{"command": "hold", "id": 5}', "'id'"),
        (b"\xff\xfe", "not JSON"),
        (b'{"command": "hold", "id": "' + b"x" * 5000 + b'"}', "exceeds"),
        (b'{"command": "goto"}', "'position': missing"),
        (b'{"command": "goto", "position": [1, 2]}', "'position.2': missing"),
        (b'{"command": "goto", "position": [1, 2, 1e6]}', "'position': 1000000.0 is not"),
        (b'{"command": "goto", "position": [1, 2, "3"]}', "'position"),
        (b'{"command": "hold", "position": [1, 2, 3]}', "only goto"),
        (b'{"command": "hold", "schema": 1}', "'schema': version 1"),
        (b'{"command": "hold", "sysid": 0}', "'sysid'"),
    ]:
        with pytest.raises(ValueError, match=fragment):
            parse_command(payload)


def test_offer_never_blocks_and_drops_the_oldest_when_full():
    bridge = MqttBridge("mqtt://127.0.0.1:1", rate_hz=1e9, queue_size=10)  # never started: nothing drains
    durations = []
    for i in range(2000):
        start = time.perf_counter()
        assert bridge.offer(sample(t=float(i))) is True
        durations.append(time.perf_counter() - start)
    assert_never_blocked(durations, "queue full")
    assert bridge.stats.dropped == 1990
    assert [r["t"] for r in bridge._samples] == [float(i) for i in range(1990, 2000)]  # the newest kept
    # a broken sample is counted, not raised; NaN never reaches JSON
    assert bridge.offer(TelemetrySample(state=object())) is False
    assert bridge.stats.offer_errors == 1
    bridge.offer(sample(position_error=float("nan")))
    assert bridge._samples[-1]["position_error"] is None


def test_rate_limit_decimates_in_wall_time():
    bridge = MqttBridge("mqtt://127.0.0.1:1", rate_hz=20.0)
    start = time.monotonic()
    while time.monotonic() - start < 0.5:
        bridge.offer(sample())
    accepted = bridge.stats.offered - bridge.stats.decimated
    assert 9 <= accepted <= 12, accepted
    assert bridge.stats.decimated > 100
    time.sleep(0.06)
    assert bridge.wants_sample() and bridge.offer(sample())
    assert not bridge.wants_sample()  # just took one: the next is due in 50 ms


def test_rate_limit_keeps_the_rate_when_offers_come_on_a_late_timer(monkeypatch):
    """The fly watcher offers every 50 ms and a bit; 60 s of it at 10 Hz must give 600 samples
    (5 % is the target), not one per two late ticks (545)."""
    import offboard.mqtt.bridge as bridge_module

    clock = {"now": 1000.0}

    class FakeTime:  # the bridge module's clock only
        monotonic = staticmethod(lambda: clock["now"])
        time = staticmethod(time.time)

    monkeypatch.setattr(bridge_module, "time", FakeTime)
    bridge = MqttBridge("mqtt://127.0.0.1:1", rate_hz=10.0, queue_size=10000)
    accepted = 0
    while clock["now"] < 1060.0:
        accepted += bridge.offer(sample())
        clock["now"] += 0.055
    assert 594 <= accepted <= 606, accepted
    clock["now"] += 5.0  # a pause: no burst of catch-up samples after it
    assert bridge.offer(sample()) and not bridge.offer(sample())


# ---------------------------------------------------------------------------- against mosquitto
async def test_telemetry_status_and_events_arrive_as_documented(broker, peer_factory):
    prefix = "test/telemetry"
    peer = peer_factory(broker.port, f"{prefix}/#")
    async with MqttBridge(broker.url, prefix=prefix, rate_hz=20.0) as bridge:
        await peer.wait(f"{prefix}/status")
        start = time.monotonic()
        while time.monotonic() - start < 0.6:  # a 250 Hz loop offering every step
            bridge.offer(sample(t=time.monotonic() - start))
            await asyncio.sleep(0.004)
        bridge.event("mode", t=1.25, mode="AUTO.LAND", previous="OFFBOARD")
        bridge.event("done", rmse=float("nan"), segments=["takeoff", "land"])
        got = await peer.wait(f"{prefix}/telemetry", count=8)
        events = await peer.wait(f"{prefix}/events", count=2)
    assert peer.on(f"{prefix}/status")[0] == "online"
    first = got[0]
    assert tuple(first) == TELEMETRY_FIELDS
    assert first["schema"] == SCHEMA_VERSION and first["seq"] == 1 and first["dropped"] == 0
    assert (first["x"], first["y"], first["z"], first["yaw"], first["r"]) == (1.0, -2.0, 3.0, 1.5, 0.6)
    assert (first["x_ref"], first["yaw_ref"], first["segment"], first["mode"]) == (1.1, 1.4, "circle", "OFFBOARD")
    assert first["armed"] is True and first["missed_deadlines"] == 2
    assert [m["seq"] for m in got] == list(range(1, len(got) + 1))
    assert len(got) <= 14, f"{len(got)} telemetry messages in 0.6 s at 20 Hz"
    assert events[0]["event"] == "mode" and events[0]["mode"] == "AUTO.LAND" and events[0]["t"] == 1.25
    assert events[1]["event"] == "done" and events[1]["rmse"] is None and events[1]["segments"] == ["takeoff", "land"]
    assert bridge.stats.connects == 1 and bridge.stats.connection_failures == 0  # NaN did not cost the connection
    await asyncio.sleep(0.1)
    assert peer.on(f"{prefix}/status")[-1] == "offline"  # clean shutdown says goodbye


def test_retained_status_and_last_will_on_abrupt_death(broker, tmp_path):
    prefix = "test/will"
    script = (
        "import asyncio, sys\n"
        "from offboard.mqtt import MqttBridge\n"
        "async def main():\n"
        f"    async with MqttBridge('{broker.url}', prefix='{prefix}') as b:\n"
        "        while not b.connected: await asyncio.sleep(0.01)\n"
        "        await asyncio.sleep(0.2)\n"
        "        print('up', flush=True)\n"
        "        await asyncio.sleep(30)\n"
        "asyncio.run(main())\n"
    )
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, cwd=ROOT, text=True)
    try:
        ready = threading.Event()
        threading.Thread(target=lambda: (child.stdout.readline(), ready.set()), daemon=True).start()
        assert ready.wait(10.0), "bridge process did not connect"

        def retained() -> str:  # what a late subscriber gets at once
            return read_retained(broker.port, f"{prefix}/status")

        assert retained() == "online"
        child.send_signal(signal.SIGKILL)  # no DISCONNECT: the broker must publish the will
        child.wait(timeout=5)
        deadline = time.monotonic() + 5.0
        status = retained()
        while status != "offline" and time.monotonic() < deadline:
            time.sleep(0.05)
            status = retained()
        assert status == "offline"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=5)


async def test_valid_command_reaches_the_callback_and_is_acked(broker, peer_factory):
    prefix = "test/cmd"
    peer = peer_factory(broker.port, f"{prefix}/command/ack")
    received: list[RemoteCommand] = []

    def on_command(cmd: RemoteCommand):
        received.append(cmd)
        return "nothing is held" if cmd.command == "resume" else None

    # a retained command left on the broker from an earlier session must not fly this one
    publish_once(broker.port, f"{prefix}/command", '{"command": "land", "id": "stale"}', retain=True)
    async with MqttBridge(broker.url, prefix=prefix, on_command=on_command) as bridge:
        acks = await peer.wait(f"{prefix}/command/ack")  # the retained one, refused on subscription
        publish_once(broker.port, f"{prefix}/command", '{"command": "land", "id": "abc"}')
        acks = await peer.wait(f"{prefix}/command/ack", count=2)
        peer.publish(f"{prefix}/command", b'{"command": "resume"}')
        acks = await peer.wait(f"{prefix}/command/ack", count=3)
    assert acks[0]["id"] == "stale" and acks[0]["result"] == "rejected" and "retained" in acks[0]["reason"]
    assert [(c.command, c.id) for c in received] == [("land", "abc"), ("resume", None)]
    assert acks[1] == {
        "schema": SCHEMA_VERSION,
        "sysid": 1,
        "id": "abc",
        "command": "land",
        "result": "accepted",
        "reason": None,
    }
    assert acks[2]["result"] == "rejected" and "nothing is held" in acks[2]["reason"]
    assert bridge.stats.commands_accepted == 1 and bridge.stats.commands_rejected == 2


async def test_malformed_commands_are_acked_counted_and_survived(broker, peer_factory):
    prefix = "test/bad"
    peer = peer_factory(broker.port, f"{prefix}/command/ack")
    calls: list[str] = []

    def handler(cmd):
        calls.append(cmd.command)
        if cmd.command == "hold":
            raise RuntimeError("consumer bug")

    bad = [b"land", b'{"command": "takeoff", "id": "t1"}', b"{}", b'{"command": "land", "alt": 5}', b"[]", b""]
    async with MqttBridge(broker.url, prefix=prefix, on_command=handler) as bridge:
        await wait_until(lambda: bridge.connected, 5.0, "connected")
        await asyncio.sleep(0.05)
        for payload in bad:
            peer.publish(f"{prefix}/command", payload)
        acks = await peer.wait(f"{prefix}/command/ack", count=len(bad))
        peer.publish(f"{prefix}/command", b'{"command": "hold"}')  # the handler raises: acked, survived
        peer.publish(f"{prefix}/command", b'{"command": "abort"}')  # and the bridge still listens
        acks = await peer.wait(f"{prefix}/command/ack", count=len(bad) + 2)
        assert bridge.connected
    assert all(a["result"] == "rejected" for a in acks[: len(bad) + 1]), acks
    assert "not JSON" in acks[0]["reason"]
    assert "'command'" in acks[1]["reason"] and acks[1]["id"] == "t1"
    assert "'command': missing" in acks[2]["reason"]
    assert "'alt': unknown field" in acks[3]["reason"]
    assert "JSON list" in acks[4]["reason"]
    assert "handler failed" in acks[len(bad)]["reason"]
    assert acks[-1]["result"] == "accepted" and acks[-1]["command"] == "abort" and acks[-1]["id"] is None
    assert calls == ["hold", "abort"]
    assert bridge.stats.commands_rejected == len(bad) + 1 and bridge.stats.commands_accepted == 1


async def test_commands_for_another_sysid_are_ignored_not_acked(broker, peer_factory):
    peer = peer_factory(broker.port, "quad-offboard/+/command/ack")
    seen: list[RemoteCommand] = []
    async with MqttBridge(broker.url, system_id=3, on_command=lambda c: seen.append(c)) as bridge:
        assert bridge.topic_command == "quad-offboard/3/command"
        await wait_until(lambda: bridge.connected, 5.0, "connected")
        await asyncio.sleep(0.05)
        peer.publish("quad-offboard/3/command", b'{"command": "hold", "id": "other", "sysid": 4}')
        peer.publish("quad-offboard/3/command", b'{"command": "warp", "sysid": 4}')  # invalid, still not ours
        peer.publish("quad-offboard/4/command", b'{"command": "land", "id": "elsewhere"}')
        peer.publish("quad-offboard/3/command", b'{"command": "hold", "id": "mine", "sysid": 3}')
        acks = await peer.wait("quad-offboard/3/command/ack")
        await asyncio.sleep(0.2)
    assert [a["id"] for a in peer.on("quad-offboard/3/command/ack")] == ["mine"]
    assert acks[0]["sysid"] == 3 and acks[0]["result"] == "accepted"
    assert [c.id for c in seen] == ["mine"] and bridge.stats.commands_ignored == 2


async def test_without_callback_commands_wait_for_poll(broker, peer_factory):
    prefix = "test/poll"
    peer = peer_factory(broker.port, f"{prefix}/command/ack")
    async with MqttBridge(broker.url, prefix=prefix) as bridge:
        await wait_until(lambda: bridge.connected, 5.0, "connected")
        await asyncio.sleep(0.05)
        assert bridge.poll_command() is None
        peer.publish(f"{prefix}/command", b'{"command": "hold", "id": "h"}')
        await peer.wait(f"{prefix}/command/ack")
        cmd = bridge.poll_command()
    assert isinstance(cmd, RemoteCommand) and (cmd.command, cmd.id) == ("hold", "h")
    assert cmd.command in COMMANDS and bridge.poll_command() is None


async def test_broker_down_at_start_then_up_then_lost_and_back(tmp_path, peer_factory):
    late = Broker(tmp_path)  # a port nobody listens on yet
    prefix = "test/late"
    bridge = MqttBridge(late.url, prefix=prefix, rate_hz=50.0, backoff_initial=0.05, backoff_max=0.3)
    durations = []

    async def fly(seconds: float):
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            t0 = time.perf_counter()
            bridge.offer(sample(t=t0))
            durations.append(time.perf_counter() - t0)
            await asyncio.sleep(0.004)

    try:
        async with bridge:
            await fly(0.4)
            assert not bridge.connected and bridge.stats.connection_failures >= 2
            late.start()
            peer = peer_factory(late.port, f"{prefix}/telemetry")
            await wait_until(lambda: bridge.connected, 5.0, "connect after the broker came up")
            await fly(0.2)
            await peer.wait(f"{prefix}/telemetry", count=3)
            late.stop()  # the broker dies mid-flight
            await fly(0.2)
            await wait_until(lambda: not bridge.connected, 3.0, "the lost connection noticed")
            late.start()
            await wait_until(lambda: bridge.stats.connects == 2, 5.0, "reconnect")
            peer2 = peer_factory(late.port, f"{prefix}/telemetry")
            await fly(0.2)
            await peer2.wait(f"{prefix}/telemetry", count=3)
    finally:
        late.stop()
    assert_never_blocked(durations, "broker away, back, lost, back")
    assert bridge.stats.connects == 2


async def test_a_silent_broker_stalls_neither_the_loop_nor_close():
    with socket.socket() as silent:  # accepts TCP (backlog) but never speaks MQTT: CONNACK never comes
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        bridge = MqttBridge(
            f"mqtt://127.0.0.1:{silent.getsockname()[1]}", connect_timeout=0.5, close_timeout=0.5, backoff_initial=0.05
        )
        bridge.start()
        durations, gaps = [], []
        last = time.perf_counter()
        deadline = time.monotonic() + 3.0
        # a 250 Hz flight loop while the bridge waits in vain for CONNACK, until it gave up once
        while (len(gaps) < 100 or not bridge.stats.connection_failures) and time.monotonic() < deadline:
            await asyncio.sleep(0.004)
            now = time.perf_counter()
            gaps.append(now - last)
            last = now
            bridge.offer(sample(t=now))
            durations.append(time.perf_counter() - now)
        assert not bridge.connected and bridge.stats.connection_failures >= 1
        assert max(gaps) < 0.25, f"event loop stalled {max(gaps) * 1e3:.0f} ms while connecting"
        assert_never_blocked(durations, "silent broker")
        start = time.monotonic()
        await bridge.close()
        assert time.monotonic() - start < 1.5


async def test_acks_are_never_dropped_while_telemetry_is(broker, peer_factory):
    """Acks wait for the broker however many there are; telemetry keeps only the newest samples."""
    prefix = "test/acks"
    late = Broker(broker.directory)  # not started yet: the bridge queues
    bridge = MqttBridge(
        late.url, prefix=prefix, rate_hz=1e9, queue_size=5, on_command=lambda c: None, backoff_initial=0.05
    )
    try:
        async with bridge:
            for i in range(120):
                bridge.inbox.handle(f'{{"command": "hold", "id": "c{i}"}}'.encode())
                bridge.offer(sample(t=float(i)))
            assert bridge.stats.dropped == 115 and len(bridge.inbox.acks) == 120
            late.start()
            peer = peer_factory(late.port, f"{prefix}/#")
            await wait_until(lambda: bridge.connected, 5.0, "connected")
            acks = await peer.wait(f"{prefix}/command/ack", count=120)
            await asyncio.sleep(0.1)
    finally:
        late.stop()
    assert [a["id"] for a in acks] == [f"c{i}" for i in range(120)]
    telemetry = peer.on(f"{prefix}/telemetry")
    assert [m["t"] for m in telemetry][-5:] == [115.0, 116.0, 117.0, 118.0, 119.0]


async def test_publishing_resumes_within_2_s_of_the_broker_restarting(tmp_path, peer_factory):
    """The broker is killed for longer than the longest backoff, then comes back on its port."""
    prefix = "test/restart"
    restarting = Broker(tmp_path).start()
    bridge = MqttBridge(restarting.url, prefix=prefix, rate_hz=20.0)
    gaps: list[float] = []
    stop = asyncio.Event()

    async def flight_loop():  # a 250 Hz loop that offers every step and must never be held up
        last = time.perf_counter()
        while not stop.is_set():
            await asyncio.sleep(0.004)
            now = time.perf_counter()
            gaps.append(now - last)
            last = now
            bridge.offer(sample(t=now))

    try:
        async with bridge:
            loop_task = asyncio.get_running_loop().create_task(flight_loop())
            await wait_until(lambda: bridge.connected, 5.0, "connected")
            restarting.stop()
            await wait_until(lambda: not bridge.connected, 3.0, "the lost connection noticed")
            await asyncio.sleep(2.5)  # well past the backoff's cap
            # the test's own blocking calls run in threads: the gaps measured are the bridge's alone
            await asyncio.to_thread(restarting.start)
            back = time.perf_counter()
            peer = await asyncio.to_thread(peer_factory, restarting.port, f"{prefix}/telemetry")
            fresh = []
            while not fresh and time.perf_counter() - back < 5.0:
                fresh = [m for m in peer.on(f"{prefix}/telemetry") if m["t"] > back]
                await asyncio.sleep(0.01)
            resumed = time.perf_counter() - back
            stop.set()
            await loop_task
    finally:
        restarting.stop()
    assert fresh, "no telemetry within 5 s of the broker's return"
    assert resumed < 2.0, f"telemetry back {resumed:.2f} s after the broker returned"
    assert max(gaps) < 0.25, f"the flight loop was held up {max(gaps) * 1e3:.0f} ms"
    assert bridge.stats.connects == 2


async def test_a_late_puback_keeps_the_connection_and_the_ack():
    """A QoS 1 publish whose PUBACK is late is paho's to deliver: the session stays, the ack
    counts as handed over; any other error still ends the session."""
    import aiomqtt

    class SlowClient:
        def __init__(self, error):
            self.error = error

        async def publish(self, *args, **kwargs):
            raise self.error

    bridge = MqttBridge("mqtt://127.0.0.1:1")
    assert await bridge._publish(SlowClient(aiomqtt.MqttError("Operation timed out")), "t/ack", {"id": "a"}, qos=1)
    assert bridge.stats.publish_timeouts == 1
    with pytest.raises(aiomqtt.MqttError):
        await bridge._publish(SlowClient(aiomqtt.MqttError("Disconnected")), "t/ack", {"id": "a"}, qos=1)


async def test_an_ack_queued_while_a_publish_waits_goes_out_before_close_returns():
    """The command that ends a flight is acked while the bridge is inside a slow telemetry
    publish, and close() follows at once: the last pass still sends the ack, then the events."""
    published: list[str] = []
    release = asyncio.Event()

    class BackedUpClient:
        async def publish(self, topic, payload, **kwargs):
            if topic.endswith("/telemetry"):
                await release.wait()
            published.append(topic)

    bridge = MqttBridge("mqtt://127.0.0.1:1", system_id=3)
    bridge._samples.append({"t": 0.0})
    receiver = asyncio.get_running_loop().create_task(asyncio.sleep(60.0))
    loop = asyncio.get_running_loop().create_task(bridge._publish_loop(BackedUpClient(), receiver))
    try:
        for _ in range(100):  # bounded: the loop is inside the telemetry publish within a few ticks
            if not bridge._samples:
                break
            await asyncio.sleep(0.01)
        bridge.inbox.handle(json.dumps({"command": "land", "id": "last"}).encode())
        bridge.event("abort", reason="remote command 'land' over MQTT")
        bridge._closing = True
        release.set()
        await asyncio.wait_for(loop, 5.0)
    finally:
        receiver.cancel()
        loop.cancel()
    assert published == ["quad-offboard/3/telemetry", "quad-offboard/3/command/ack", "quad-offboard/3/events"]
