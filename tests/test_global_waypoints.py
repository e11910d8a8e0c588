"""Proxy waypoints: monotone progress, ≥ ℓ away except at the end, re-plans, stalls."""

from __future__ import annotations

import numpy as np
import pytest

from planner.global_planner.waypoints import ProxyWaypoints, densify

BENT = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 25.0, 0.0], [30.0, 25.0, 40.0],
                 [5.0, 25.0, 40.0]])


def test_densify_keeps_vertices_and_spacing():
    dense, arc = densify(BENT, 0.5)
    gaps = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    assert gaps.max() <= 0.5 + 1e-12
    assert np.allclose(np.diff(arc), gaps)
    for v in BENT:
        assert np.min(np.linalg.norm(dense - v, axis=1)) < 1e-12
    assert arc[-1] == pytest.approx(30 + 25 + 40 + 25)


def walk(path: np.ndarray, wp: ProxyWaypoints, rng, step: float = 2.0, noise: float = 0.6,
         max_steps: int = 500):
    """A robot that moves ``step`` toward the proxy each update, with Gaussian jitter."""
    r = path[0].copy()
    records = []
    for _ in range(max_steps):
        proxy = wp.update(r)
        records.append((r.copy(), proxy, wp.proxy_index, wp.progress_index, wp.finished))
        if np.linalg.norm(r - wp.target) < 1.0:
            break
        d = proxy - r
        n = np.linalg.norm(d)
        r = r + (d / n) * min(step, n) + rng.normal(scale=noise, size=3)
    return records


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_proxies_advance_monotonically_and_stay_lookahead_away(seed):
    ell = 12.0
    wp = ProxyWaypoints(BENT, lookahead=ell)
    records = walk(BENT, wp, np.random.default_rng(seed))
    assert np.linalg.norm(records[-1][0] - BENT[-1]) < 1.0  # it gets there
    proxy_idx = np.array([r[2] for r in records])
    progress_idx = np.array([r[3] for r in records])
    assert np.all(np.diff(proxy_idx) >= 0)
    assert np.all(np.diff(progress_idx) >= 0)
    for r, proxy, _, _, finished in records:
        dist = np.linalg.norm(proxy - r)
        if finished:
            assert np.allclose(proxy, BENT[-1])
        else:
            assert dist >= ell - 1e-9
    # Before the end, the proxy is the *first* remaining point at least ℓ away: the dense point
    # just before it (if at or past the progress point) is nearer than ℓ.
    wp2 = ProxyWaypoints(BENT, lookahead=ell)
    p = wp2.update(np.array([10.0, 1.0, 0.0]))
    i = wp2.proxy_index
    assert np.linalg.norm(p - [10.0, 1.0, 0.0]) >= ell
    assert np.linalg.norm(wp2.path[i - 1] - [10.0, 1.0, 0.0]) < ell


def test_final_target_when_nearer_than_lookahead():
    wp = ProxyWaypoints(BENT, lookahead=12.0)
    for x in np.linspace(5.0, 29.0, 13):
        wp.update(np.array([x, 0.0, 0.0]))
    proxy = wp.update(np.array([10.0, 25.0, 40.0]))  # a leap: within ℓ of the final target
    assert np.allclose(proxy, BENT[-1]) and wp.finished


def test_backward_noise_does_not_move_the_proxy_back():
    wp = ProxyWaypoints(BENT, lookahead=12.0)
    first = wp.update(np.array([20.0, 0.0, 0.0]))
    again = wp.update(np.array([14.0, 0.0, 0.0]))  # pushed back 6 a
    assert wp.proxy_index >= 0 and np.allclose(first, again)
    assert wp.progress == pytest.approx(20.0)


def test_distance_to_path_stall_and_replace_path():
    wp = ProxyWaypoints(BENT, lookahead=12.0)
    wp.update(np.array([10.0, 4.0, 0.0]))
    assert wp.distance_to_path == pytest.approx(4.0)
    assert not wp.strayed(6.0) and wp.strayed(3.0)
    for _ in range(60):
        wp.update(np.array([10.0, 4.0, 0.0]))
    assert wp.stalled(steps=50, min_advance=1.0)
    assert wp.advance(50) == 0.0
    wp.replace_path(np.array([[10.0, 4.0, 0.0], [10.0, 40.0, 0.0]]))
    assert wp.replans == 1 and not wp.stalled(steps=50)
    assert wp.progress == 0.0 and wp.remaining == pytest.approx(36.0)
    proxy = wp.update(np.array([10.0, 4.0, 0.0]))
    assert proxy == pytest.approx([10.0, 16.0, 0.0], abs=0.5)
    moving = ProxyWaypoints(BENT, lookahead=12.0)
    for x in range(0, 30, 2):
        moving.update(np.array([float(x), 0.0, 0.0]))
    assert not moving.stalled(steps=10, min_advance=5.0)
    assert moving.advance(10) == pytest.approx(20.0)


def test_single_point_path_and_bad_arguments():
    wp = ProxyWaypoints(np.array([[1.0, 2.0, 3.0]]))
    assert np.allclose(wp.update(np.zeros(3)), [1, 2, 3]) and wp.finished
    with pytest.raises(ValueError):
        ProxyWaypoints(BENT, lookahead=0.0)
    with pytest.raises(ValueError):
        ProxyWaypoints(np.zeros((0, 3)))
