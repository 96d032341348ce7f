"""`swarm bench tick`: a robot's Python work per tick, stage by stage, the way a robot runs it.

A robot process does its tick once every 100 ms with other processes running in
between, so its code and data are cold when a sense message comes; timed warm,
back to back, the same work costs a fraction (docs/benchmarks.md, "Runtime").
This bench replays the sense payloads the world sends robot 0 of a scenario
(made by the in-process engine, tick by tick, each with γ relayed as the world
relays it), through the functions a robot process calls on them, and before
each tick writes through a buffer larger than the caches. It times each stage
with `time.perf_counter_ns`: sense decode (γ with it), the checks of the sense
and of γ, the step (law, integration, command) and the command's encode, and
the whole.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from swarm.leader import gamma_message
from swarm.limits_scalar import leader_problem_few, sense_problem_few
from swarm.messages import Command, Sense
from swarm.robot import Brain
from swarm.world.engine import Engine
from swarm.world.outbound import sense_messages
from swarm.world.scenario import load_scenario

# Bytes written before each tick: more than this machine's last-level cache.
FLUSH_BYTES = 64 * 1024 * 1024
# Ticks timed at most (each tick's payloads are held in memory; an open-ended scenario has no end).
MAX_TICKS = 10_000
STAGES = ("sense decode", "checks", "step", "encode")


def payloads(scenario_name: str, robot: int, ticks: int) -> list[bytes]:
    """The sense payloads robot gets at each of the scenario's first ticks."""
    scenario = load_scenario(scenario_name)
    engine = Engine(scenario)
    out = []
    for k in range(ticks):
        world = engine.world
        snapshot = world.snapshot()
        leader = gamma_message(scenario.leader, k, world.time)
        out.append(sense_messages(world, snapshot.detections, snapshot.ranges, leader=leader)[robot].pack())
        q_gamma, p_gamma = engine.gamma()
        world.step(engine.act(snapshot, q_gamma, p_gamma))
    return out


def time_ticks(scenario_name: str, robot: int, ticks: int, flush: bool) -> dict[str, float]:
    """Median µs of each stage over the ticks, and of their sum."""
    scenario = load_scenario(scenario_name)
    brain = Brain(robot, scenario.robot_spec)
    limits = brain.spec.limits
    junk = np.zeros(FLUSH_BYTES // 8) if flush else None
    times: dict[str, list[float]] = {stage: [] for stage in (*STAGES, "total")}
    for sense_bytes in payloads(scenario_name, robot, ticks):
        if junk is not None:
            junk += 1.0   # every cache line of the buffer written: the robot's own lines evicted
        t0 = time.perf_counter_ns()
        sense = Sense.unpack(sense_bytes)
        t1 = time.perf_counter_ns()
        sense_problem_few(limits, sense.pose, sense.points)
        leader = sense.leader
        if leader is not None:
            leader_problem_few(limits, leader.q, leader.p)
        t2 = time.perf_counter_ns()
        command = brain.step(sense, leader)
        t3 = time.perf_counter_ns()
        Command(robot=robot, tick=sense.tick, velocity=command, sense_stamp_ns=sense.stamp_ns,
                model=brain.model).pack()
        t4 = time.perf_counter_ns()
        for stage, a, b in zip(STAGES, (t0, t1, t2, t3), (t1, t2, t3, t4), strict=True):
            times[stage].append((b - a) / 1e3)
        times["total"].append((t4 - t0) / 1e3)
    return {stage: round(statistics.median(values), 1) for stage, values in times.items()}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="diamond", help="scenario file or built-in name (default: diamond)")
    p.add_argument("--ticks", type=int, default=200, help="ticks to time (default 200)")
    p.add_argument("--robot", type=int, default=0, help="the robot whose messages are replayed (default 0)")
