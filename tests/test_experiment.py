"""A small version of the paper's multi-obstacle study (Sec. VI, Fig. 8)."""

import numpy as np

from swarm.tools.studies.experiment import Study, run_experiment
from swarm.world.layouts import lattice, min_gap, random_layout


def _args(**kw):
    return Study(**{"name": "lattice", "deltas": (1.0, 2.0), "robots": (10,), "trials": 3, **kw})


def test_lattice_gaps_are_delta():
    for delta in (1.0, 1.4, 2.0):
        assert abs(min_gap(lattice(delta)) - delta) < 1e-9


def test_random_layouts_keep_their_gap():
    for seed in range(5):
        centres = random_layout(np.random.default_rng(seed), min_gap=1.4)
        assert len(centres) == 15 and min_gap(centres) >= 1.4


def test_wide_gaps_let_far_more_robots_through_than_narrow_ones():
    report = run_experiment(_args())
    by_delta = {r["delta"]: r for r in report["results"]}
    assert by_delta[2.0]["pass_rate_mean"] > by_delta[1.0]["pass_rate_mean"] + 0.5
    assert all(r["collisions"] == 0 for r in report["results"])


def test_same_seed_same_numbers_whatever_the_pool():
    one = run_experiment(_args(deltas=(1.4,), trials=2, workers=1))
    two = run_experiment(_args(deltas=(1.4,), trials=2, workers=2))
    assert one == two
