"""The escape layer (swarm/escape.py): silent where the paper's law works, the
same bits for a robot alone as in the batch, and it frees trapped robots."""

import dataclasses
import json

import numpy as np
import pytest
from conftest import SCENARIOS
from processes import swarm_up

from swarm.escape import EscapeParams, EscapeState, escape_input
from swarm.escape_loop import escape_one, initial_memory
from swarm.law import LawParams
from swarm.laws import Seen
from swarm.step import control_points, escaping_step
from swarm.tools.studies.experiment import Trial, run_trial, trial_scenario
from swarm.tools.studies.trial_metrics import area_end
from swarm.world.engine import Engine, simulate
from swarm.world.scenario import Polygon, load_scenario

GAINS = LawParams()


def _on(scenario, **changes):
    return dataclasses.replace(scenario, escape=dataclasses.replace(scenario.escape, enabled=True, **changes))


def _filled(q_then: np.ndarray, params: EscapeParams) -> EscapeState:
    """A state whose whole window saw the robots at q_then (N, 2)."""
    state = EscapeState.initial(len(q_then), params)
    positions = np.repeat(q_then[:, None, :], state.window, axis=1)
    return dataclasses.replace(state, positions=positions, steps=np.full(len(q_then), state.window))


@pytest.mark.parametrize("case, fires", [
    ("stuck", True),              # far from γ, no progress, a wall between
    ("near gamma", False),        # within `far` of γ
    ("progressing", False),       # moved 1 m towards γ over the window
    ("nothing ahead", False),     # the only point it detects is behind it
    ("nothing seen", False),
])
def test_detection_needs_distance_no_progress_and_something_in_the_way(case, fires):
    params = EscapeParams(enabled=True)
    q = np.array([[0.0, 0.0]])
    q_gamma = np.array([2.0 if case == "near gamma" else 6.0, 0.0])
    then = np.array([[-1.0, 0.0]]) if case == "progressing" else q
    points = {"nothing ahead": [[-0.6, 0.0]], "nothing seen": np.zeros((0, 2))}.get(case, [[0.6, 0.0]])
    points = np.array(points, dtype=float).reshape(-1, 2)
    owner = np.zeros(len(points), dtype=np.int64)
    u, state = escape_input(params, GAINS, _filled(then, params), q, q_gamma, np.array([0.1, 0.0]), owner, points)
    assert bool(state.active[0]) is fires
    assert bool(np.any(u != 0.0)) is fires


def test_the_turn_keeps_a_robot_on_its_own_side_of_gammas_path():
    """Two robots stuck square in front of one wall split and go round its two ends."""
    params = EscapeParams(enabled=True, method="circulate")
    q = np.array([[0.0, 0.5], [0.0, -0.5]])
    points = np.array([[0.6, 0.5], [0.6, -0.5]])
    u, state = escape_input(params, GAINS, _filled(q, params), q, np.array([6.0, 0.0]), np.array([0.1, 0.0]),
                            np.array([0, 1]), points)
    assert state.circling.all()
    assert u[0, 1] > 0.0 > u[1, 1]


def test_in_free_space_escape_never_fires_and_theorem1_still_holds(free):
    """20 robots, 300 s: with escape on, not one bit differs from the paper's law, and H never rises."""
    plain = simulate(free)
    escaping = simulate(_on(free), record_hamiltonian=True)
    np.testing.assert_array_equal(escaping.q, plain.q)
    np.testing.assert_array_equal(escaping.p, plain.p)
    assert escaping.hamiltonian is not None   # record_hamiltonian=True
    rise = np.diff(escaping.hamiltonian)
    assert rise.max() <= 1e-9 * np.abs(escaping.hamiltonian).max()


def test_each_robot_alone_computes_the_bits_of_the_batch_and_the_scalar_twin_agrees():
    """What lockstep relies on: robot i's row of the engine's escaping step is what
    robot i computes from its own rows and its own state, through a whole escape;
    and the batched layer is its per-robot scalar twin (swarm/escape_loop.py)."""
    scenario = dataclasses.replace(load_scenario(SCENARIOS / "pocket.toml").with_duration(160.0),
                                   robots=dataclasses.replace(load_scenario("pocket").robots, count=6))
    engine = Engine(scenario)
    assert engine.escape is not None   # the pocket scenario has escape on
    states = [EscapeState(*(getattr(engine.escape, f.name)[i:i + 1] for f in dataclasses.fields(EscapeState)))
              for i in range(6)]
    ps = [engine.p[i:i + 1].copy() for i in range(6)]
    memories = [initial_memory(engine.spec.escape) for _ in range(6)]
    fired = circled = False
    for _ in range(scenario.world.ticks):
        q_gamma, p_gamma = engine.gamma()
        snapshot = engine.world.snapshot()
        q = control_points(engine.spec, engine.world.q, engine.world.headings)
        seen = engine.seen(snapshot, q)
        extra, _ = escape_input(engine.spec.escape, engine.spec.gains, engine.escape, q, q_gamma, p_gamma,
                                seen.owner, seen.points)
        for i in range(6):
            mine = seen.owner == i
            alone = Seen(owner=np.zeros(int(mine.sum()), dtype=np.int64), points=seen.points[mine])
            ps[i], _, states[i] = escaping_step(engine.spec, states[i], q[i:i + 1], engine.world.headings[i:i + 1],
                                                ps[i], q_gamma, p_gamma, alone, engine.world.dt)
            # the scalar twin, written apart, agrees to rounding
            u, memories[i] = escape_one(engine.spec.escape, engine.spec.gains, memories[i], tuple(q[i]),
                                        tuple(q_gamma), tuple(p_gamma), [tuple(x) for x in seen.points[mine]])
            np.testing.assert_allclose(u, extra[i], rtol=0, atol=1e-12)
        engine.world.step(engine.act(snapshot, q_gamma, p_gamma))
        for i in range(6):
            assert np.array_equal(ps[i][0], engine.p[i])
            for f in dataclasses.fields(EscapeState):
                assert np.array_equal(getattr(states[i], f.name)[0], getattr(engine.escape, f.name)[i]), f.name
            assert (memories[i]["active"], memories[i]["circling"]) == (engine.escape.active[i],
                                                                        engine.escape.circling[i])
        fired |= bool(engine.escape.active.any())
        circled |= bool(engine.escape.circling.any())
    assert fired and circled


@pytest.mark.parametrize("delta", [1.0, 1.1, 1.2, 1.3])
def test_a_lone_robot_trapped_by_a_lattice_gap_gets_through(delta):
    trial = Trial("lattice", delta, 1, 0, "sakai", 300.0, "diamond")
    assert run_trial(trial)["pass_rate"] == 0.0
    row = run_trial(dataclasses.replace(trial, escape="scenario"))
    assert row["pass_rate"] == 1.0 and row["collisions"] == 0
    assert row["min_distance"] >= 0.4
    assert row["velocity_error"] < 5e-2


def test_the_pocket_holds_the_papers_law_and_escape_frees_every_robot():
    trial = Trial("pocket", None, 10, 0, "sakai", 400.0, "pocket")
    assert run_trial(dataclasses.replace(trial, escape="off"))["pass_rate"] == 0.0
    row = run_trial(trial)
    assert row["pass_rate"] == 1.0 and row["collisions"] == 0
    assert row["min_distance"] >= 0.4
    assert row["velocity_error"] < 5e-2


def test_the_kobuki_flock_gets_past_the_box_whole_only_with_escape():
    box = load_scenario("kobuki_box")
    obstacle = box.obstacles[0]
    assert isinstance(obstacle, Polygon)
    end = max(v[0] for v in obstacle.vertices)
    stuck = simulate(dataclasses.replace(box, escape=EscapeParams()))
    assert not (stuck.q[-1][:, 0] > end).all()
    result = simulate(box)
    assert (result.q[-1][:, 0] > end).all()
    assert result.metrics["collisions"] == 0 and result.metrics["min_distance"] >= 0.4
    assert result.metrics["final_velocity_error"] < 5e-2


def test_area_end_of_a_lattice_trial_is_unchanged_by_escape():
    trial = Trial("lattice", 1.2, 20, 0, "sakai", 300.0, "diamond")
    assert area_end(trial_scenario(trial)) == area_end(trial_scenario(dataclasses.replace(trial, escape="gain")))
    assert trial_scenario(dataclasses.replace(trial, escape="gain")).escape.method == "gain"
    assert not trial_scenario(trial).escape.enabled


@pytest.mark.integration
def test_lockstep_up_with_escaping_kobuki_unicycles_equals_sim(tmp_path):
    """Robot processes keep their own escape memory and compute the engine's bits:
    unicycles with laser scans in front of the box, escaping by both stages within 60 s."""
    text = (SCENARIOS / "kobuki_box.toml").read_text().replace("duration = 200.0", "duration = 60.0").replace(
        "enabled = true", 'enabled = true\nmethod = "both"\nfar = 1.0\nwindow = 4.0\nramp = 4.0')
    scenario_file = tmp_path / "escaping.toml"
    scenario_file.write_text(text)
    scenario = load_scenario(scenario_file)
    engine = Engine(scenario)
    assert engine.escape is not None   # kobuki_box has escape on
    stages: set[str] = set()
    for _ in range(scenario.world.ticks):
        engine.step()
        stages |= {"pushing"} if (engine.escape.active & ~engine.escape.circling).any() else set()
        stages |= {"circling"} if engine.escape.circling.any() else set()
    assert stages == {"pushing", "circling"}
    out = tmp_path / "up.npz"
    with swarm_up(tmp_path, str(scenario_file), "--timeout", "10", "--json", "--out", str(out)) as up:
        code, stdout, stderr = up.wait(timeout=600)
        assert code == 0, stderr
    result = simulate(scenario)
    data = np.load(out)
    for key in ("q", "p"):
        np.testing.assert_array_equal(data[key], getattr(result, key), err_msg=key)
    assert json.loads(stdout) == result.metrics
