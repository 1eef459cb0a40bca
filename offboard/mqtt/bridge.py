"""The bridge between one flight and the broker (aiomqtt): it can never stall a flight.

The flight loop hands samples to ``MqttBridge.offer(sample)``, a synchronous call that never
blocks, never raises and never waits for the broker; a background task publishes them. The
broker may be absent, refuse, or vanish mid-flight: the bridge retries every ``backoff_max``
seconds at most (1 s by default) and the flight goes on. No MQTT type crosses into the client:
commands come out as ``RemoteCommand`` objects, through a plain callback or ``poll_command()``.

What is queued while the broker is away: the newest ``queue_size`` telemetry samples (the oldest
is dropped, and counted in ``dropped``), the newest 200 events, and every ack (acks are never
dropped: each answers a command someone waits on). On reconnection acks go first, then events,
then telemetry, oldest first. Topics and payloads: README.md "MQTT" and ``offboard.mqtt.schema``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import math
import random
import socket
import time
from dataclasses import dataclass

import aiomqtt
import paho.mqtt.client as paho

from offboard.errors import InputError
from offboard.log import json_safe
from offboard.mqtt.address import MqttAddress, check_topic_root, parse_mqtt_url
from offboard.mqtt.inbox import CommandCallback, CommandInbox
from offboard.mqtt.schema import (
    SCHEMA_VERSION,
    RemoteCommand,
    TelemetrySample,
    finite_or_none,
    telemetry_record,
)


async def cancel_receiver(task: asyncio.Task) -> None:
    """Stop a task reading a broker connection and wait for it: its cancellation, or the
    connection's own error as it goes, is the expected end."""
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
        await task


log = logging.getLogger("offboard.mqtt")


class _DebugOnly(logging.LoggerAdapter):
    """paho/aiomqtt log a lost socket as an ERROR; for a best-effort side channel that is
    routine (the bridge reports outages once itself), so their records go out at DEBUG."""

    def log(self, level, msg, *args, **kwargs):
        super().log(logging.DEBUG, msg, *args, **kwargs)


_library_log = _DebugOnly(logging.getLogger("offboard.mqtt.client"), {})


# ---------------------------------------------------------------------------- the bridge
@dataclass
class BridgeStats:
    offered: int = 0  # offer() calls
    decimated: int = 0  # offers skipped by the rate limit (expected: the loop runs faster)
    dropped: int = 0  # accepted samples pushed out of the full queue (oldest first)
    offer_errors: int = 0  # samples offer() could not read (the call still returned)
    published: int = 0  # telemetry messages handed to the broker connection
    events_dropped: int = 0
    publish_errors: int = 0
    publish_timeouts: int = 0  # QoS 1 messages whose PUBACK took longer than 2 s (still delivered)
    connects: int = 0  # successful connections (more than 1 = reconnects)
    connection_failures: int = 0  # attempts refused, timed out, or connections lost
    commands_received: int = 0
    commands_accepted: int = 0
    commands_rejected: int = 0  # malformed, or refused by the consumer
    commands_ignored: int = 0  # addressed to another sysid
    last_error: str = ""


class MqttBridge:
    """Telemetry, status and events out; commands in. ``start()`` (or ``async with``) returns at
    once: the connection is made, retried and remade in a background task.

    ``on_command(cmd) -> None | str``: called in the event loop for each valid command; return
    None to accept it, or a reason to reject it (sent in the ack). It must not block. Without a
    callback, valid commands wait in a bounded queue for ``poll_command()``.
    """

    def __init__(
        self,
        address: MqttAddress | str,
        *,
        system_id: int = 1,
        prefix: str | None = None,
        rate_hz: float = 10.0,
        queue_size: int = 50,
        on_command: CommandCallback | None = None,
        identifier: str | None = None,
        keepalive: int = 10,
        connect_timeout: float = 2.0,
        backoff_initial: float = 0.25,
        backoff_max: float = 1.0,
        close_timeout: float = 1.5,
    ):
        if isinstance(address, str):
            address = parse_mqtt_url(address)
        if not (isinstance(rate_hz, (int, float)) and rate_hz > 0 and not math.isnan(rate_hz)):
            raise InputError(f"MQTT telemetry rate {rate_hz!r}: expected a positive number of Hz")
        if not isinstance(queue_size, int) or queue_size < 1:
            raise InputError(f"MQTT queue size {queue_size!r}: expected an integer >= 1")
        self.address = address
        self._client_options = address.client_options()  # bad TLS files are refused here, before a flight
        self.system_id = int(system_id)
        self.prefix = check_topic_root(prefix or f"{address.root}/{self.system_id}", "MQTT topic prefix")
        self.topic_status = f"{self.prefix}/status"
        self.topic_telemetry = f"{self.prefix}/telemetry"
        self.topic_events = f"{self.prefix}/events"
        self.topic_command = f"{self.prefix}/command"
        self.topic_ack = f"{self.prefix}/command/ack"
        self.period = 1.0 / rate_hz
        self.identifier = identifier or f"quad-offboard-{int(system_id)}-{random.getrandbits(32):08x}"
        self.keepalive = keepalive
        self.connect_timeout = connect_timeout
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.close_timeout = close_timeout
        self.stats = BridgeStats()
        self.connected = False
        self._samples: collections.deque[dict] = collections.deque(maxlen=queue_size)
        self._events: collections.deque[dict] = collections.deque(maxlen=200)
        self.inbox = CommandInbox(self.system_id, self.topic_command, self.stats, on_command)
        self._acks = self.inbox.acks  # published first on every connection
        self._next_accept = 0.0  # monotonic time of the next sample the rate limit lets in
        self._seq = 0
        self._task: asyncio.Task | None = None
        self._closing = False
        self._wake: asyncio.Event | None = None  # cuts a backoff sleep short on close()
        self._outage_reported = False

    # ------------------------------------------------------------------ the flight loop's side
    def offer(self, sample: TelemetrySample) -> bool:
        """Hand over a sample; True if queued for publishing. Never blocks, never raises: it may be
        called at every control step (the rate limit keeps one sample per period of wall time)."""
        try:
            self.stats.offered += 1
            now = time.monotonic()
            if now < self._next_accept:
                self.stats.decimated += 1
                return False
            # a fixed schedule, not "a period after the last one": a caller that offers on a
            # timer of its own (the fly watcher, every 50 ms and a bit) then still gets rate_hz
            # on average, not one sample every two late ticks
            if now - self._next_accept > self.period:
                self._next_accept = now  # behind by more than a period (a pause): start afresh
            self._next_accept += self.period
            record = telemetry_record(sample, self.system_id)
            if len(self._samples) == self._samples.maxlen:
                self.stats.dropped += 1  # deque(maxlen) pushes the oldest out
            self._samples.append(record)
            return True
        except Exception as error:  # a bad sample must not reach into the flight loop
            self.stats.offer_errors += 1
            self.stats.last_error = f"offer: {type(error).__name__}: {error}"
            return False

    def wants_sample(self) -> bool:
        """True if offer() would take a sample now: lets a 250 Hz loop skip building one."""
        return time.monotonic() >= self._next_accept

    def event(self, name: str, t: float | None = None, **details) -> None:
        """Queue an event for ``PREFIX/events`` (never blocks, never raises)."""
        try:
            record = {
                "schema": SCHEMA_VERSION,
                "sysid": self.system_id,
                "event": str(name),
                "wall_time": time.time(),
                "t": finite_or_none(t) if t is not None else None,
            }
            record.update(details)
            if len(self._events) == self._events.maxlen:
                self.stats.events_dropped += 1
            self._events.append(record)
        except Exception as error:
            self.stats.last_error = f"event: {type(error).__name__}: {error}"

    def poll_command(self) -> RemoteCommand | None:
        """The oldest valid command not yet taken (when no ``on_command`` callback is set)."""
        return self.inbox.poll()

    @property
    def on_command(self) -> CommandCallback | None:
        """The flight's command callback (see the class docstring); settable after construction."""
        return self.inbox.on_command

    @on_command.setter
    def on_command(self, callback: CommandCallback | None) -> None:
        self.inbox.on_command = callback

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> MqttBridge:
        self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    def start(self) -> None:
        if self._task is None:
            self._wake = asyncio.Event()
            self._task = asyncio.get_running_loop().create_task(self._run(), name=f"mqtt bridge {self.address}")

    async def close(self) -> None:
        """Publish what is queued and ``offline`` (retained), disconnect; bounded by close_timeout."""
        task = self._task
        if task is None or task.done():
            return
        self._closing = True
        if self._wake is not None:  # start() made it with the task
            self._wake.set()
        with contextlib.suppress(Exception):  # a timeout included: the task is cancelled below
            await asyncio.wait_for(asyncio.shield(task), self.close_timeout)
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    # ------------------------------------------------------------------ the background task
    async def _run(self) -> None:
        wake = self._wake
        assert wake is not None  # start() makes it before the task
        backoff = self.backoff_initial
        while not self._closing:
            try:
                if await self._reachable():
                    await self._session()
                    backoff = self.backoff_initial
                    if self._closing:
                        return
                else:
                    self.stats.connection_failures += 1
            except aiomqtt.MqttError as error:
                self.stats.connection_failures += 1
                self.stats.last_error = f"broker {self.address}: {error}"
            except asyncio.CancelledError:
                raise
            except Exception as error:  # never let the bridge die of a surprise; keep retrying
                self.stats.connection_failures += 1
                self.stats.last_error = f"bridge: {type(error).__name__}: {error}"
                log.debug("MQTT bridge error", exc_info=True)
            finally:
                self.connected = False
            if not self._outage_reported and not self._closing:  # one warning per outage, not per retry
                log.warning("MQTT: %s; retrying in the background", self.stats.last_error)
                self._outage_reported = True
            log.debug("MQTT: retry in %.2f s", backoff)
            if self._closing:
                return
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), backoff * random.uniform(0.8, 1.2))
            backoff = min(backoff * 2.0, self.backoff_max)

    async def _reachable(self) -> bool:
        """A TCP probe that is cancellable (aiomqtt connects in an executor thread that cannot be
        cancelled: a refused or silent broker is found here, without tying up a thread)."""
        try:
            _, writer = await asyncio.wait_for(
                asyncio.open_connection(self.address.host, self.address.port), self.connect_timeout
            )
        except (TimeoutError, OSError, socket.gaierror) as error:
            self.stats.last_error = f"broker {self.address} unreachable: {error or type(error).__name__}"
            log.debug("MQTT: %s", self.stats.last_error)
            return False
        writer.close()
        return True

    async def _session(self) -> None:
        will = aiomqtt.Will(self.topic_status, b"offline", qos=1, retain=True)
        async with aiomqtt.Client(
            self.address.host,
            self.address.port,
            **self._client_options,
            identifier=self.identifier,
            will=will,
            logger=_library_log,  # type: ignore[arg-type]  # typed as a Logger; an adapter serves the same calls
            keepalive=self.keepalive,
            timeout=self.connect_timeout,
            max_queued_outgoing_messages=200,
        ) as client:
            self.connected = True
            self.stats.connects += 1
            log.log(
                logging.WARNING if self._outage_reported else logging.INFO,
                "MQTT: connected to %s, topics under %s/",
                self.address,
                self.prefix,
            )
            self._outage_reported = False
            await client.subscribe(self.topic_command, qos=1)
            await client.publish(self.topic_status, b"online", qos=1, retain=True)
            receiver = asyncio.get_running_loop().create_task(self._receive(client))
            try:
                await self._publish_loop(client, receiver)
            finally:
                await cancel_receiver(receiver)
            if self._closing:  # a clean goodbye: the will is not sent on DISCONNECT
                await client.publish(self.topic_status, b"offline", qos=1, retain=True, timeout=0.5)

    async def _publish_loop(self, client: aiomqtt.Client, receiver: asyncio.Task) -> None:
        idle = min(0.02, self.period / 2.0)
        while True:
            # read before the queues are drained, so that the last pass starts after close(): what
            # was queued while a publish of the pass before waited (a backed-up socket), such as
            # the ack of the command that ended the flight, still goes out
            closing = self._closing
            if receiver.done():  # the connection is gone (the receiver saw it first)
                receiver.result()
                raise aiomqtt.MqttError("connection lost")
            while self._acks:
                # an ack leaves the queue only once handed to the connection: a lost or backed-up
                # connection keeps it for the next one
                if not await self._publish(client, self.topic_ack, self._acks[0], qos=1):
                    break
                self._acks.popleft()
            while self._events:
                await self._publish(client, self.topic_events, self._events.popleft(), qos=1)
            while self._samples:
                record = self._samples.popleft()
                self._seq += 1
                record["seq"] = self._seq
                record["dropped"] = self.stats.dropped
                # retained: a monitor that subscribes later sees each vehicle's newest sample at once
                if await self._publish(client, self.topic_telemetry, record, qos=0, retain=True):
                    self.stats.published += 1
            if closing:
                return
            await asyncio.sleep(idle)

    async def _publish(self, client: aiomqtt.Client, topic: str, record: dict, qos: int, retain: bool = False) -> bool:
        """True once handed to the connection; False if its outgoing queue is full (dropped here)."""
        try:
            payload = json.dumps(record, separators=(",", ":"), allow_nan=False, default=str)
        except ValueError:  # a NaN/inf in an event's details: JSON has none, send null
            payload = json.dumps(json_safe(record), separators=(",", ":"), allow_nan=False, default=str)
        try:
            await client.publish(topic, payload, qos=qos, retain=retain, timeout=2.0)
        except aiomqtt.MqttCodeError as error:
            if error.rc == paho.MQTT_ERR_QUEUE_SIZE:  # the socket is backed up: skip, go on
                self.stats.publish_errors += 1
                self.stats.last_error = f"publish {topic}: {error}"
                return False
            raise
        except aiomqtt.MqttError as error:
            if "timed out" not in str(error):
                raise
            # no PUBACK in time (a loaded machine, a slow broker): the message is paho's now, and
            # it retransmits it on this connection; tearing the connection down would lose it
            self.stats.publish_timeouts += 1
        return True

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            if not message.topic.matches(self.topic_command):
                continue
            self.inbox.handle(message.payload, retained=bool(message.retain))
