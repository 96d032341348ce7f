"""The robot's own law step, without transport."""

import numpy as np
import pytest
from processes import Outbox

from swarm.config import ConfigError
from swarm.law import LawParams, sakai
from swarm.messages import Leader, Sense
from swarm.robot import Brain
from swarm.step import RobotSpec


def _sense(tick: int, points: np.ndarray | None = None, pose: tuple[float, float] = (0.0, 0.0),
           leader: Leader | None = None) -> Sense:
    return Sense(robot=0, tick=tick, time=tick * 0.1, dt=0.1, pose=np.array([*pose, 0.0]),
                 velocity=np.zeros(2), points=np.zeros((0, 2)) if points is None else points, leader=leader)


def test_one_robot_step_is_the_batched_law_for_that_robot():
    brain = Brain(0, RobotSpec("sakai", LawParams()))
    brain.p = np.array([0.2, -0.1])
    points = np.array([[0.5, 0.1], [-0.3, 0.4]])
    leader = Leader(tick=4, time=0.4, q=np.array([1.0, 0.0]), p=np.array([0.1, 0.0]))
    p = brain.step(_sense(4, points, pose=(0.1, 0.0)), leader)
    u = sakai(np.array([[0.1, 0.0]]), np.array([[0.2, -0.1]]), leader.q, leader.p,
              np.zeros(2, dtype=int), points, LawParams())
    assert np.array_equal(p, np.array([0.2, -0.1]) + u[0] * 0.1)


def test_without_a_leader_the_robot_brakes_to_rest():
    brain = Brain(0, RobotSpec("sakai", LawParams()))
    brain.p = np.array([0.3, 0.2])
    old = Leader(tick=0, time=0.0, q=np.array([50.0, 0.0]), p=np.array([1.0, 0.0]))
    for tick in range(10, 400):
        brain.step(_sense(tick), old)   # leader 10+ ticks stale: ignored
    assert np.linalg.norm(brain.p) < 1e-6


def test_a_robot_refuses_the_law_that_needs_neighbours_velocities():
    with pytest.raises(ConfigError, match="olfati-saber"):
        Brain(0, RobotSpec("olfati-saber", LawParams()))


def test_a_robot_stops_without_sense_and_follows_a_restarted_world():
    from swarm.robot import RobotNode
    from swarm.transport import Drops
    out = Outbox()
    node = RobotNode(Brain(0, RobotSpec("sakai", LawParams())), out, False, Drops("test"), "k")
    leader = Leader(tick=50, time=5.0, q=np.array([5.0, 0.0]), p=np.array([0.1, 0.0]))
    for tick in range(50, 53):
        node.on_sense(_sense(tick, leader=leader if tick == 50 else None), "k")
    assert [c.tick for c in out.sent] == [50, 51, 52] and np.linalg.norm(out.sent[-1].velocity) > 0
    node.heard -= 1.0                       # 1 s of silence: 10 ticks of 0.1 s
    node.watchdog(None)
    assert out.sent[-1].tick == 52 and np.all(out.sent[-1].velocity == 0.0)   # stopped, once
    node.watchdog(None)
    assert len(out.sent) == 4
    node.on_sense(_sense(0), "k")           # a restarted world counts from 0 again
    assert out.sent[-1].tick == 0 and len(out.sent) == 5
    node.on_sense(_sense(0), "k")           # but a repeated tick is still stale
    assert len(out.sent) == 5


def _run(run_id, phase="running", mode="realtime"):
    from swarm.messages import Run
    return Run(run=run_id, phase=phase, mode=mode, tick=0, dt=0.1, timeout=2.0, robots=1, digest="d", host="h",
               pid=1, version="v")


def test_a_robot_follows_the_announced_run_and_no_other_while_it_runs():
    from swarm.robot import RobotNode
    from swarm.transport import Drops
    out, drops = Outbox(), Drops("test")
    node = RobotNode(Brain(0, RobotSpec("sakai", LawParams())), out, False, drops, "k")
    node.on_run(_run(7, mode="lockstep"), "k")
    assert node.lockstep
    node.on_sense(_sense(0, leader=Leader(tick=0, time=0.0, q=np.array([5.0, 0.0]), p=np.array([0.1, 0.0]))), "k")
    assert [c.tick for c in out.sent] == [0]            # the sense message carries its tick's γ
    node.on_run(_run(8), "k")                           # another run while sense messages come
    assert node.run is not None and node.run.run == 7 and drops.as_dict() == {"another run": 1}
    node.on_run(_run(7, phase="finished", mode="lockstep"), "k")
    assert node.finished and np.all(node.brain.p == 0.0)
    node.on_run(_run(9), "k")                           # the next run, from a clean start
    assert node.run is not None
    assert node.run.run == 9 and not node.lockstep and not node.finished and node.last_tick == -1
    node.on_sense(_sense(0), "k")                       # realtime: no wait for the leader
    assert [c.tick for c in out.sent] == [0, 0]


def test_the_relayed_leader_is_checked_and_the_last_good_one_kept():
    """γ comes in the sense message: a good one is used; a bad one is dropped (counted as the
    leader's) and does not replace it; a sense message without one keeps the last."""
    from swarm.robot import RobotNode
    from swarm.transport import Drops
    out, drops = Outbox(), Drops("test")
    node = RobotNode(Brain(0, RobotSpec("sakai", LawParams())), out, False, drops, "k")

    def leader(tick, x):
        return Leader(tick=tick, time=0.0, q=np.array([x, 0.0]), p=np.zeros(2))
    node.on_sense(_sense(2, leader=leader(2, 3.0)), "k")
    node.on_sense(_sense(3, leader=leader(3, 1e308)), "k")
    assert node.leader is not None
    assert node.leader.tick == 2 and node.leader.q[0] == 3.0 and drops.as_dict() == {"leader out of bounds": 1}
    node.on_sense(_sense(4), "k")          # nothing new: the last good leader stays
    assert node.leader is not None and node.leader.tick == 2
    node.on_sense(_sense(5, leader=leader(5, 9.0)), "k")
    assert node.leader is not None and node.leader.tick == 5 and [c.tick for c in out.sent] == [2, 3, 4, 5]


@pytest.mark.parametrize("law", ["sakai", "sakai-projection"])
def test_the_direct_step_of_a_point_robot_is_single_steps_to_the_bit(law):
    """Brain.step on a point robot without escape runs the scalar twin on the message's own
    numbers; the general path (control points, Seen, single_step) must give the same bits,
    tick after tick, with the leader fresh, stale and absent."""
    import dataclasses

    from swarm.tools.studies.tick_bench import payloads
    from swarm.world.scenario import load_scenario
    spec = dataclasses.replace(load_scenario("diamond").robot_spec, law=law)
    for robot in (0, 7):
        direct, general = Brain(robot, spec), Brain(robot, spec)
        general.direct = False
        assert direct.direct
        for k, sense_bytes in enumerate(payloads("diamond", robot, 80)):
            sense = Sense.unpack(sense_bytes)
            leader = None if k % 17 == 5 else sense.leader
            if leader is not None and k % 13 == 4:
                leader = dataclasses.replace(leader, tick=max(0, leader.tick - 10))   # stale
            a, b = direct.step(sense, leader), general.step(sense, leader)
            assert a.tobytes() == b.tobytes() and direct.p.tobytes() == general.p.tobytes(), (robot, k)


def _token(kind):
    from types import SimpleNamespace

    import zenoh
    return SimpleNamespace(kind=getattr(zenoh.SampleKind, kind))   # on_world_token reads only the kind


def _node_in_run_1(out):
    from swarm.robot import RobotNode
    from swarm.transport import Drops
    node = RobotNode(Brain(0, RobotSpec("sakai", LawParams())), out, False, Drops("test"), "k")
    node.world = True
    node.on_run(_run(1), "k")
    for tick in range(30):
        node.on_sense(_sense(tick, leader=Leader(tick=tick, time=0.1 * tick, q=np.array([5.0, 0.0]),
                                                 p=np.array([0.1, 0.0]))), "k")
    return node


def test_a_runs_end_taken_out_after_the_next_worlds_token_still_ends_it():
    """A robot takes its slow rings out a few times a second, the token's changes first: a
    world that finished and left, and a next one that came, are one batch (DELETE, PUT,
    'finished' of run 1, run 2). Run 1 ends and run 2 is followed."""
    out = Outbox()
    node = _node_in_run_1(out)
    node.on_world_token(_token("DELETE"))
    node.on_world_token(_token("PUT"))
    node.on_run(_run(1, phase="finished"), "k")
    assert node.finished
    node.on_run(_run(2, phase="waiting"), "k")
    node.on_run(_run(2), "k")
    assert node.run is not None and node.run.run == 2 and not node.finished and node.last_tick == -1
    assert "another run" not in node.drops.as_dict()


def test_a_sense_on_a_clock_that_went_back_reads_the_slow_rings_first():
    """The next world's first sense can come before the robot's main loop has taken out the
    end of run 1 and the start of run 2: the sense callback takes them first, and steps tick 0
    from rest (not from run 1's velocity), as `swarm sim` does."""
    out = Outbox()
    node = _node_in_run_1(out)
    assert np.linalg.norm(node.brain.p) > 0
    waiting = [lambda: node.on_world_token(_token("DELETE")), lambda: node.on_world_token(_token("PUT")),
               lambda: node.on_run(_run(1, phase="finished"), "k"), lambda: node.on_run(_run(2), "k")]

    def take_slow():
        while waiting:
            waiting.pop(0)()
    node.take_slow = take_slow
    fresh = Brain(0, RobotSpec("sakai", LawParams()))
    first = _sense(0, leader=Leader(tick=0, time=0.0, q=np.array([5.0, 0.0]), p=np.array([0.1, 0.0])))
    node.on_sense(first, "k")
    assert node.run is not None and node.run.run == 2 and out.sent[-1].tick == 0
    np.testing.assert_array_equal(out.sent[-1].velocity, fresh.step(first, first.leader))
