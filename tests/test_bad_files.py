"""Hostile recordings (docs/reliability.md, "Bad files"): real MCAP files built byte by byte,
run through the real `swarm analyze`, `swarm replay` and `swarm export` processes,
whose peak RSS is measured from a parent process of their own."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, Header, McapRecord, Message, Metadata
from processes import free_port

from swarm.messages import WorldState
from swarm.tools.record.mcap_file import MAX_MESSAGE_BYTES, MCAP_MAGIC

DATA = Path(__file__).parent / "data"
SCENARIO = (DATA / "golden.toml").read_text()
# What the three tools may use on any file, hostile or not (docs/reliability.md, "Bad files").
RSS_LIMIT_MB = 300
MEGABYTE = 1_000_000
ZENOH = ["--listen", "tcp/127.0.0.1:0"]


def _prelude(b: RecordBuilder) -> None:
    b.write(MCAP_MAGIC)
    Header(profile="swarm", library="hostile").write(b)
    Metadata(name="swarm", metadata={"scenario": SCENARIO}).write(b)


def _chunk(records: bytes, *, declared: int | None = None, frame: bytes | None = None) -> Chunk:
    data = frame if frame is not None else zstandard.ZstdCompressor().compress(records)
    return Chunk(message_start_time=0, message_end_time=0,
                 uncompressed_size=len(records) if declared is None else declared,
                 uncompressed_crc=0, compression="zstd", data=data)


def _zeros_frame(size: int) -> bytes:
    """A zstd frame that says (and decompresses to) size zero bytes, built without holding them."""
    out = zstandard.ZstdCompressor(level=1).compressobj(size=size)
    block = bytes(1 << 20)
    parts = [out.compress(block) for _ in range(size // len(block))]
    return b"".join(parts) + out.flush()


def _records(*records) -> bytes:
    b = RecordBuilder()
    for r in records:
        r.write(b)
    return b.end()


def _junk_chunk(first_seq: int, count: int) -> Chunk:
    """count tiny messages on a key no tool decodes: holding each in memory costs ~300 bytes."""
    one = _records(Message(channel_id=1, sequence=0, log_time=1, publish_time=1, data=b"x" * 16))
    return _chunk(_records(Channel(id=1, schema_id=0, topic="swarm/junk", message_encoding="msgpack",
                                   metadata={})) + one * count)


def hostile(path: Path, bomb: str) -> Path:
    """A 1 MB recording (the issue's size) with a valid scenario, many tiny messages,
    incompressible ones up to 1 MB, a message larger than any of ours, and then a chunk
    that would take gigabytes: one whose frame says 2 GiB while the chunk says 1 KiB
    ("lying"), or one that honestly says 2 GiB ("declared")."""
    b = RecordBuilder()
    _prelude(b)
    per_chunk = 100_000
    _junk_chunk(0, per_chunk).write(b)
    big = _records(Channel(id=2, schema_id=0, topic="swarm/big", message_encoding="msgpack", metadata={}),
                   Message(channel_id=2, sequence=0, log_time=2, publish_time=2, data=bytes(MAX_MESSAGE_BYTES + 1)))
    frame = _zeros_frame(2 << 30)
    after = len(_chunk(big).data) + len(frame) + 1024   # the filler's end to the footer
    rng = np.random.default_rng(25)
    filler = Channel(id=3, schema_id=0, topic="swarm/filler", message_encoding="msgpack", metadata={})
    sequence = 0
    while b.count + after < MEGABYTE:
        _chunk(_records(filler, *(Message(channel_id=3, sequence=sequence + i, log_time=3, publish_time=3,
                                          data=rng.bytes(4096)) for i in range(16)))).write(b)
        sequence += 16
    _chunk(big).write(b)
    _chunk(b"", declared=1024 if bomb == "lying" else 2 << 30, frame=frame).write(b)
    path.write_bytes(b.end())
    return path


def _peak(argv: list[str], timeout: float = 300) -> tuple[int, str, float]:
    """(exit code, stderr, peak RSS in MB) of the command, measured by a parent of its own
    (RUSAGE_CHILDREN of that parent sees this child only)."""
    probe = ("import json, resource, subprocess, sys\n"
             "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)\n"
             "print(json.dumps([r.returncode, r.stderr, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss]))\n")
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, timeout=timeout,
                          check=True)
    code, stderr, maxrss_kb = json.loads(done.stdout)
    return code, stderr, maxrss_kb / 1024


@pytest.mark.parametrize("bomb", ["lying", "declared"])
def test_analyze_replay_and_export_of_a_memory_bomb_stay_bounded(tmp_path, bomb):
    path = hostile(tmp_path / f"{bomb}.mcap", bomb)
    assert MEGABYTE <= path.stat().st_size < 2 << 20
    swarm = [sys.executable, "-m", "swarm.cli"]
    runs = {"analyze": swarm + ["analyze", str(path), "--json"],
            "export": swarm + ["export", "foxglove", str(path), str(tmp_path / "out.mcap")],
            "replay": swarm + ["replay", str(path), "--speed", "0", *ZENOH]}
    for verb, argv in runs.items():
        code, stderr, peak_mb = _peak(argv)
        assert "Traceback" not in stderr, (verb, stderr)
        assert code in (0, 1, 2), (verb, code, stderr)
        assert peak_mb < RSS_LIMIT_MB, (verb, peak_mb)
        if verb == "analyze":
            # it says where reading stopped, and that it stopped at the chunk, not before it
            assert "chunk" in stderr and "uncompressed" in stderr or "decompresses" in stderr, stderr


def test_a_message_over_the_largest_type_is_skipped_and_counted(tmp_path):
    from swarm.tools.record.mcap_file import read_header
    rec = read_header(hostile(tmp_path / "h.mcap", "lying"))
    assert rec.skipped == {"too large": 1}
    assert not rec.complete and "chunk" in rec.error
    filler = rec.count - 100_000   # the tiny messages, then the 4 KiB ones in chunks of 16
    assert filler > 0 and filler % 16 == 0, rec.count


def _states_file(path: Path, robots_per_tick: list[int]) -> Path:
    """A recording of the golden scenario whose states have these robot counts."""
    b = RecordBuilder()
    _prelude(b)
    records: list[McapRecord] = [Channel(id=1, schema_id=0, topic="swarm/world/state", message_encoding="msgpack",
                                         metadata={})]
    for tick, n in enumerate(robots_per_tick):
        state = WorldState(tick=tick, time=tick * 0.01, q=np.zeros((n, 2)), p=np.zeros((n, 2)),
                           alive=np.ones(n, dtype=np.uint8), late=np.zeros(n, dtype=np.uint32))
        records.append(Message(channel_id=1, sequence=tick, log_time=tick, publish_time=tick, data=state.pack()))
    _chunk(_records(*records)).write(b)
    path.write_bytes(b.end())
    return path


def _swarm(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarm.cli", *argv], capture_output=True, text=True, timeout=timeout)


def _one_line(done: subprocess.CompletedProcess, code: int = 2) -> str:
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == code, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len([line for line in lines if "error" in line]) == 1, done.stderr
    return lines[-1]


def _golden_robots() -> int:
    from swarm.world.scenario import scenario_from_text
    return scenario_from_text(SCENARIO, "golden.toml").robots.count


@pytest.mark.parametrize("verb", ["analyze", "export"])
def test_robot_counts_that_change_between_ticks_or_are_zero_are_one_line(tmp_path, verb):
    n = _golden_robots()
    for name, counts in {"changing": [n, n, n + 3], "zero": [0, 0]}.items():
        path = _states_file(tmp_path / f"{name}.mcap", counts)
        args = [str(path)] if verb == "analyze" else ["foxglove", str(path), str(tmp_path / "o.mcap")]
        line = _one_line(_swarm(verb, *args))
        assert ("changes between ticks" if name == "changing" else "no robots") in line


def test_states_with_more_robots_than_the_scenario_warn(tmp_path):
    n = _golden_robots()
    done = _swarm("analyze", str(_states_file(tmp_path / "more.mcap", [n + 2] * 3)), "--json")
    assert done.returncode == 0, done.stderr
    assert "2 more robots than the scenario" in done.stderr
    assert json.loads(done.stdout)["extra_robots"] == 2


def test_analyze_of_a_run_with_gaps_gives_the_runs_length(tmp_path):
    from swarm.tools.record.analyze import analyze
    golden = analyze(DATA / "golden.mcap")
    n = _golden_robots()
    b = RecordBuilder()
    _prelude(b)
    records: list[McapRecord] = [Channel(id=1, schema_id=0, topic="swarm/world/state", message_encoding="msgpack",
                                         metadata={})]
    for tick in (0, 1, 7, 10):   # ticks 2-6, 8, 9 lost
        state = WorldState(tick=tick, time=tick * 0.01, q=np.arange(2 * n, dtype=float).reshape(n, 2) * 3,
                           p=np.zeros((n, 2)), alive=np.ones(n, dtype=np.uint8), late=np.zeros(n, dtype=np.uint32))
        records.append(Message(channel_id=1, sequence=tick, log_time=tick, publish_time=tick, data=state.pack()))
    _chunk(_records(*records)).write(b)
    path = tmp_path / "gaps.mcap"
    path.write_bytes(b.end())
    report = analyze(path)
    assert report["metrics"]["ticks"] == 10
    assert report["states_missing"] == 7
    assert golden["states_missing"] == 0


def test_export_refuses_to_overwrite_its_input(tmp_path):
    source = tmp_path / "in.mcap"
    source.write_bytes((DATA / "golden.mcap").read_bytes())
    before = source.read_bytes()
    (tmp_path / "sub").mkdir()
    for target in (source, tmp_path / "sub" / ".." / "in.mcap"):
        line = _one_line(_swarm("export", "foxglove", str(source), str(target)))
        assert "is the recording being read" in line
    os.link(source, tmp_path / "hard.mcap")
    _one_line(_swarm("export", "foxglove", str(source), str(tmp_path / "hard.mcap")))
    assert source.read_bytes() == before


def test_replay_refusals_are_one_line(tmp_path):
    fox = tmp_path / "fox.mcap"
    subprocess.run([sys.executable, "-m", "swarm.cli", "export", "foxglove", str(DATA / "golden.mcap"), str(fox)],
                   check=True, capture_output=True, timeout=120)
    golden = str(DATA / "golden.mcap")
    cases = {(str(fox),): "none of its", (golden, "--topics", "a//b"): "--topics",
             (golden, "--speed", "1e-300"): "--speed", (golden, "--speed", "nan"): "--speed",
             (golden, "--speed", "inf"): "--speed"}
    for args, words in cases.items():
        assert words in _one_line(_swarm("replay", *args, *ZENOH)), args


def test_replay_of_many_topics_stops_on_sigterm(tmp_path):
    """50 000 keys: declaring a publisher for each up front took ~45 s (20 000: 18 s), SIGTERM ignored meanwhile."""
    b = RecordBuilder()
    _prelude(b)
    records: list[McapRecord] = []
    for i in range(50_000):
        records.append(Channel(id=i + 1, schema_id=0, topic=f"swarm/many/{i}", message_encoding="msgpack",
                               metadata={}))
        records.append(Message(channel_id=i + 1, sequence=0, log_time=i * 10**9, publish_time=0,
                               data=msgpack.packb({"i": i})))
    _chunk(_records(*records)).write(b)
    path = tmp_path / "many.mcap"
    path.write_bytes(b.end())
    replay = subprocess.Popen([sys.executable, "-m", "swarm.cli", "replay", str(path), "--speed", "1",
                               "--listen", f"tcp/127.0.0.1:{free_port()}"],
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(3.0)  # well into the replay, whose log times span 50 000 s
        assert replay.poll() is None, replay.stderr.read() if replay.stderr else ""
        replay.send_signal(signal.SIGTERM)
        _, stderr = replay.communicate(timeout=30)
        assert replay.returncode == 0, stderr
        assert "Traceback" not in stderr
    finally:
        if replay.poll() is None:
            os.killpg(replay.pid, signal.SIGKILL)
            replay.wait()
