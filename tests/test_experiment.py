"""A small version of the paper's multi-obstacle study (Sec. VI, Fig. 8)."""

import numpy as np

from swarm.tools.studies.experiment import Study, Trial, batches, run_experiment, run_trials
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


def test_batched_rows_are_the_rows_of_one_trial_per_task():
    trials = [Trial("lattice", delta, n, seed, "sakai", 40.0, "diamond", escape)
              for delta in (1.0, 1.4) for n in (1, 10) for seed in (0, 1, 2) for escape in (None, "gain")]
    one = run_trials(trials, workers=1, batch=1)
    for workers in (1, 2):
        batched = run_trials(trials, workers=workers, batch=8)
        assert len(batched) == len(one)
        for a, b in zip(one, batched, strict=True):
            assert a.keys() == b.keys()
            for key, value in a.items():
                if isinstance(value, float):
                    assert abs(b[key] - value) <= 1e-9, key
                else:
                    assert b[key] == value, key


def test_batches_keep_one_swarm_size_and_every_worker_busy():
    trials = [Trial("lattice", 1.4, n, seed, "sakai", 1.0, "diamond") for n in (1, 20) for seed in range(10)]
    groups = batches(trials, size=8, workers=2)
    assert sorted(i for g in groups for i in g) == list(range(len(trials)))
    assert all(len({trials[i].robots for i in g}) == 1 and len(g) <= 8 for g in groups)
    assert max(len(g) for g in batches(trials[:6], size=64, workers=2)) == 3
