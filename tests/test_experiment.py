"""A small version of the paper's multi-obstacle study (Sec. VI, Fig. 8)."""

import argparse

import numpy as np

from tools.experiment import BASE, run_experiment
from world.layouts import OBSTACLE_RADIUS, lattice, min_gap, random_layout


def _args(**kw):
    base = dict(name="lattice", delta=[1.0, 2.0], robots=[10], trials=3, law="sakai", workers=1,
                seed=0, duration=None, scenario=str(BASE))
    base.update(kw)
    return argparse.Namespace(**base)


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
    one = run_experiment(_args(delta=[1.4], trials=2, workers=1))
    two = run_experiment(_args(delta=[1.4], trials=2, workers=2))
    assert one == two
