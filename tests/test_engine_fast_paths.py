"""The engine's fast paths against their slow, obviously-correct twins, bit for bit.

Each twin is the formula the fast path replaced (bump's where() chain, clamp_speed
by hypot alone, the KD-tree pairs ordered by argsort with their squares by einsum,
clip_to_bounds by its comparisons, np.roll): the engine's outputs must not change
by a bit (a lockstep run equals `swarm sim` bit for bit, docs/data/*.json were made
with them).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm.law import LawParams, _sigma_lengths, bump, sigma_norm_scalar
from swarm.limits import Limits, clamp_speed, clip_to_bounds
from swarm.world.sensing import ALL_PAIRS_MAX, _closest_on_own_polygon, close_pairs, robot_pairs


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def twin_bump(z: np.ndarray, h: float) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    ramp = 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h)))
    return np.where(z < h, 1.0, np.where(z <= 1.0, ramp, 0.0)) * (z >= 0.0)


@pytest.mark.parametrize("h", [0.2, 0.9, 0.0, 0.5])
@pytest.mark.parametrize("shape", [(0,), (1,), (7,), (2, 513), (3, 5, 48)])
def test_bump_is_its_where_chain(h: float, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(len(shape))
    z = rng.uniform(-0.5, 1.5, shape)
    special = [h, 1.0, 0.0, -0.0, np.nan, np.inf, -np.inf, np.nextafter(h, 2.0), np.nextafter(1.0, 2.0)]
    z.reshape(-1)[:len(special)] = special[:z.size]
    with np.errstate(invalid="ignore"):
        want = twin_bump(z, h)
    got = bump(z, h)
    assert got.shape == want.shape and bits(got) == bits(want)
    number = np.array(0.5)   # a number gives a number, as before
    assert type(bump(number, h)) is type(twin_bump(number, h)) and bump(number, h) == twin_bump(number, h)


def twin_clamp(v: np.ndarray, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    speed = np.hypot(v[:, 0], v[:, 1])
    fast = ~(speed <= max_speed)
    if not fast.any():
        return v, fast
    finite = np.isfinite(speed)
    scale = np.where(finite, max_speed / np.where(fast & finite, speed, 1.0), 0.0)
    return np.where(fast[:, None], np.where(finite[:, None], v * scale[:, None], 0.0), v), fast


@pytest.mark.parametrize("max_speed", [1.0, 0.7, 1e-3, np.inf])
def test_clamp_speed_is_hypots_clamp(max_speed: float) -> None:
    rng = np.random.default_rng(3)
    for spread in (0.1, 0.6, 0.7071, 1.0, 3.0):
        for n in (0, 1, 20, 1000):
            v = rng.normal(0.0, spread * (max_speed if np.isfinite(max_speed) else 1.0), (n, 2))
            if n > 5:   # on the limit, a hair below and above it, and what is no number
                v[0] = (max_speed, 0.0)
                v[1] = (np.nextafter(max_speed, 0.0) / np.sqrt(2.0),) * 2
                v[2] = (np.nan, 0.0)
                v[3] = (np.inf, 1.0)
                v[4] = (1e200, 1e200)
            with np.errstate(over="ignore", invalid="ignore"):
                got, got_fast = clamp_speed(v, max_speed)
                want, want_fast = twin_clamp(v, max_speed)
            assert bits(got) == bits(want) and bits(got_fast) == bits(want_fast), (spread, n)


def test_clip_to_bounds_is_its_comparisons() -> None:
    rng = np.random.default_rng(4)
    for limits in (Limits(), Limits(bounds=((-3.0, -1.0), (5.0, 2.0)))):
        low, high = np.array(limits.bounds[0]), np.array(limits.bounds[1])
        for scale in (0.5, 2.0, 1e5):
            q = rng.normal(0.0, scale, (200, 2))
            q[7] = (np.nan, 0.0)
            got, outside = clip_to_bounds(q, limits)
            want_outside = np.any((q < low) | (q > high), axis=1)
            assert bits(outside) == bits(want_outside)
            assert bits(got) == bits(np.clip(q, low, high) if want_outside.any() else q)
        inside = rng.uniform(-0.9, 0.9, (50, 2))
        got, outside = clip_to_bounds(inside, limits)
        assert got is inside and not outside.any()


def twin_close_pairs(q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The KD-tree pairs of every trial, ordered by an argsort of their keys, squares by einsum."""
    t, n, _ = q.shape
    parts = [robot_pairs(q[k], reach) for k in range(t)]
    i = np.concatenate([k * n + a for k, (a, _) in enumerate(parts)])
    j = np.concatenate([k * n + b for k, (_, b) in enumerate(parts)])
    order = np.argsort(i * n + j)
    i, j = i[order], j[order]
    flat = q.reshape(-1, 2)
    offset = flat[i] - flat[j]
    return i, j, np.einsum("ki,ki->k", offset, offset)


@pytest.mark.parametrize("trials", [1, 3])
def test_kd_tree_pairs_are_the_argsorted_einsum_ones(trials: int) -> None:
    rng = np.random.default_rng(trials)
    n = ALL_PAIRS_MAX + 40
    for spread in (1.5, 3.0, 6.0):
        q = rng.uniform(-spread, spread, (trials, n, 2))
        got, want = close_pairs(q, 1.0), twin_close_pairs(q, 1.0)
        assert len(want[0]) > n   # many pairs: not a comparison of nothing
        for a, b in zip(got, want, strict=True):
            assert a.dtype == b.dtype and bits(a) == bits(b)


def twin_own_polygon(q: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """_closest_on_own_polygon with np.roll, as it was written."""
    b = np.roll(vertices, -1, axis=1)
    edge = b - vertices
    length2 = np.einsum("nmi,nmi->nm", edge, edge)
    rel = q[:, None, :] - vertices
    t = np.clip(np.einsum("nmi,nmi->nm", rel, edge) / np.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    candidates = vertices + t[..., None] * edge
    gap = candidates - q[:, None, :]
    best = np.argmin(np.einsum("kvi,kvi->kv", gap, gap), axis=1)
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
    return candidates[np.arange(len(q)), best], np.all(cross >= 0.0, axis=1)


def test_own_polygons_are_the_np_roll_ones() -> None:
    rng = np.random.default_rng(5)
    for count in (0, 1, 30):
        vertices = rng.normal(0.0, 1.0, (count, 5, 2))
        q = rng.normal(0.0, 2.0, (count, 2))
        for a, b in zip(_closest_on_own_polygon(q, vertices), twin_own_polygon(q, vertices), strict=True):
            assert a.dtype == b.dtype and bits(a) == bits(b)


def test_sigma_lengths_in_floats_are_sigma_norm_scalars() -> None:
    rng = np.random.default_rng(6)
    for _ in range(2000):
        eps1, eps2, d, r = rng.uniform((0.01, 0.001, 0.1, 0.1), (1.0, 0.1, 5.0, 5.0)).tolist()
        params = LawParams(eps1=eps1, eps2=eps2, d=d, r=r)
        want = [float(sigma_norm_scalar(x, eps1, eps2)) for x in (d, r)]
        assert list(_sigma_lengths(params)) == want
