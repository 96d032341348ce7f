"""`swarm view` (here through `swarm replay --view`, which serves a file as `swarm view`
serves a run) against hostile input: an event nested 1000 deep, and a WebSocket client
that floods the SDK with subscriptions to channels that do not exist (real processes,
a real file, a real WebSocket client on loopback)."""

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest
from processes import free_port

from swarm.keys import Keys
from swarm.messages import BadMessage, Event
from swarm.tools.record.mcap_file import RecordingWriter, read_recording
from swarm.tools.record.view import SDK_LOG_BURST
from swarm.tools.studies.foxglove_client import SUBPROTOCOL, watch

pytestmark = pytest.mark.integration
KEYS = Keys()
DATA = Path(__file__).resolve().parent / "data"


def _deep_event(depth: int) -> bytes:
    """An Event whose detail nests depth maps (msgpack's own packer refuses past 511)."""
    head = msgpack.packb({"v": Event.VERSION, "type": Event.TYPE, "kind": "lost", "tick": 3, "robot": 1,
                          "stamp_ns": 1})
    inner = b"\x81\xa1a" * (depth - 1) + b"\x80"
    return bytes([head[0] + 1]) + head[1:] + msgpack.packb("detail") + inner


def test_the_wire_refuses_a_map_nested_deeper_than_its_cap():
    with pytest.raises(BadMessage) as e:
        Event.unpack(_deep_event(1000))
    assert e.value.reason == "too deep"
    assert Event.unpack(_deep_event(3)).detail == {"a": {"a": {}}}


def _replay_view(tmp_path: Path, extra: list[tuple[str, bytes]], port: int) -> subprocess.Popen:
    """replay --view of golden.mcap with extra messages amid it, at half speed."""
    source = read_recording(DATA / "golden.mcap")
    path = tmp_path / "hostile.mcap"
    writer = RecordingWriter(path, source.metadata["swarm"])
    middle = len(source.messages) // 2
    for k, m in enumerate(source.messages):
        writer.add(m.topic, m.data, m.log_time, m.publish_time)
        if k == middle:
            for key, payload in extra:
                writer.add(key, payload, m.log_time, m.publish_time)
    writer.close()
    return subprocess.Popen([sys.executable, "-m", "swarm.cli", "replay", str(path), "--speed", "0.3",
                             "--view", str(port),
                             "--listen", f"tcp/127.0.0.1:{free_port()}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _end(replay: subprocess.Popen) -> str:
    try:
        replay.send_signal(signal.SIGTERM)
        _, stderr = replay.communicate(timeout=60)
        assert replay.returncode == 0, stderr
        return stderr
    finally:
        if replay.poll() is None:
            os.killpg(replay.pid, signal.SIGKILL)
            replay.wait()


def test_an_event_nested_1000_deep_does_not_end_the_view(tmp_path):
    port = free_port()
    replay = _replay_view(tmp_path, [(KEYS.events, _deep_event(1000))] * 3, port)
    seen = watch(f"ws://127.0.0.1:{port}", seconds=12.0)    # subscribed to /swarm/events throughout
    late = watch(f"ws://127.0.0.1:{port}", seconds=1.0, connect_timeout=10.0)
    stderr = _end(replay)
    assert "Traceback" not in stderr, stderr
    assert seen.counts.get("/swarm/scene", 0) > 0
    assert late.subprotocol == SUBPROTOCOL                     # still serving after the event


async def _flood(url: str, subscriptions: int) -> None:
    from websockets.asyncio.client import connect
    from websockets.typing import Subprotocol
    deadline = time.monotonic() + 60
    while True:
        try:
            ws = await connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    from websockets.exceptions import ConnectionClosed
    async with ws:
        try:
            for i in range(subscriptions):
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": 10**6 + i}]}))
            await asyncio.sleep(1.0)
        except ConnectionClosed:
            # the server cut the flooding client off (its send queue full of error statuses the client does
            # not read, seen on a loaded machine): a defence, not a failure; the log is what is checked
            pass


def test_a_client_subscribing_to_unknown_channels_cannot_flood_the_log(tmp_path):
    port = free_port()
    replay = _replay_view(tmp_path, [], port)
    asyncio.run(_flood(f"ws://127.0.0.1:{port}", 5000))
    stderr = _end(replay)
    unknown = [line for line in stderr.splitlines() if "unknown channel" in line]
    assert 0 < len(unknown) <= SDK_LOG_BURST, len(unknown)
    assert "Traceback" not in stderr


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


async def _resubscribe(url: str, ids_per_channel: int, loops: int) -> int:
    """One client: every advertised channel subscribed under ids_per_channel ids in one
    request (the SDK refuses such a request and drops the client: then reconnect), then
    `loops` subscribe / unsubscribe pairs on a real channel. Returns the channels seen."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed
    from websockets.typing import Subprotocol

    async def advertised(ws) -> list[int]:
        while True:
            frame = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(frame, str) and json.loads(frame).get("op") == "advertise":
                return [c["id"] for c in json.loads(frame)["channels"]]

    def client():
        return connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=30, max_size=None)

    async with await client() as ws:
        channels = await advertised(ws)
        many = [{"id": k * len(channels) + i + 1, "channelId": c}
                for k in range(ids_per_channel) for i, c in enumerate(channels)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": many}))
        try:
            await asyncio.wait_for(ws.recv(), 2.0)
        except (TimeoutError, ConnectionClosed):
            pass
    async with await client() as ws:
        channels = await advertised(ws)
        for k in range(loops):
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k + 1, "channelId": channels[0]}]}))
            await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [k + 1]}))
        await asyncio.sleep(1.0)
    return len(channels)


@pytest.mark.integration
def test_a_client_subscribing_thousands_of_times_or_in_a_loop_costs_the_view_no_memory(tmp_path):
    """`replay --view`: a client subscribes to every channel under 500 ids each (thousands of
    subscriptions in one request), then subscribes and unsubscribes 3000 times. The view's
    RSS grows by less than 30 MB, it still serves a well-behaved client, one line per SDK
    burst at most, no traceback (foxglove-sdk keeps one subscription per client and channel)."""
    port = free_port()
    url = f"ws://127.0.0.1:{port}"
    replay = _replay_view(tmp_path, [], port)
    try:
        watch(url, seconds=1.0)   # served, and settled past its first drawing
        before = _rss_mb(replay.pid)
        channels = asyncio.run(_resubscribe(url, 500, 3000))
        grown = _rss_mb(replay.pid) - before
        late = watch(url, seconds=1.0, connect_timeout=10.0)
    finally:
        stderr = _end(replay)
    assert channels >= 4
    assert grown < 30, grown
    # served: the handshake and the channels advertised to it. Not a count of scenes: the replay may have
    # played to its end while a loaded machine got through the 3000 subscriptions (seen once in CI)
    assert late.subprotocol == SUBPROTOCOL and "/swarm/scene" in late.schemas, late
    assert "Traceback" not in stderr, stderr
