"""The pure watchdogs beside the daemon: frozen frames and an approach without progress."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dipd.config import ControlConfig
from dipd.runtime.frozen import HISTORY, FrozenFrames
from dipd.runtime.progress import ProgressMonitor
from dipd.sources.scripted import add_frame_grain, render


def _scene(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (480, 640, 3), dtype=np.uint8)


def test_a_repeated_buffer_is_frozen_and_a_live_sensor_is_not() -> None:
    f = FrozenFrames(0.02)
    img = _scene()
    for i in range(5):
        f.add(img.copy(), i * 0.1)
    assert f.frozen_for(0.4) == 0.4 - 0.1  # frozen since the second identical frame
    rng = np.random.default_rng(1)
    for i in range(5, 10):  # the same still scene through a sensor with noise σ = 1 level
        noisy = np.clip(img + rng.normal(0.0, 1.0, img.shape), 0, 255).astype(np.uint8)
        f.add(noisy, i * 0.1)
        assert f.frozen_for(i * 0.1) == 0.0
    assert f.last_diff is not None and f.last_diff > 4 * f.max_diff  # a wide margin


def test_the_scripted_camera_grain_is_a_live_sensor_to_the_watchdog() -> None:
    f = FrozenFrames(0.02)
    for n in range(6):
        f.add(add_frame_grain(render(640, 480, (300.0, 200.0, 56.0, 56.0)), n), n / 30)
        assert f.frozen_for(n / 30) == 0.0


def test_a_reopened_camera_starts_afresh() -> None:
    f = FrozenFrames(0.02)
    img = _scene()
    f.add(img, 0.0)
    f.add(img, 1.0)
    assert f.frozen_for(2.0) == 1.0
    f.reset()
    f.add(img, 3.0)
    assert f.frozen_for(3.0) == 0.0


CFG = dataclasses.replace(ControlConfig(), progress_timeout_s=8.0, progress_min_gain=0.1,
                          progress_min_surge=0.05)


def test_pushing_at_a_box_that_does_not_grow_ends_after_the_timeout() -> None:
    p = ProgressMonitor(CFG)
    assert p.update(0.0, 0.02, 0.3) is None
    assert p.update(7.9, 0.021, 0.3) is None
    reason = p.update(8.1, 0.021, 0.3)
    assert reason is not None and "no progress" in reason and "8.1 s" in reason


def test_a_growing_box_is_progress_and_not_pushing_stops_the_clock() -> None:
    p = ProgressMonitor(CFG)
    area = 0.02
    for i in range(40):  # 10 % growth every 4 s: slow, but progress
        t = i * 0.5
        area = 0.02 * 1.1 ** (t // 4 + 1)
        assert p.update(t, area, 0.3) is None
    p.reset()
    for i in range(40):  # centring only (surge ~ 0): however long, not "stuck"
        assert p.update(i * 0.5, 0.02, 0.01) is None


@given(st.lists(st.floats(0.001, 0.5), min_size=2, max_size=50), st.floats(0.06, 1.0))
def test_it_never_fires_before_the_timeout(areas: list[float], surge: float) -> None:
    p = ProgressMonitor(CFG)
    for i, a in enumerate(areas):
        t = i * (CFG.progress_timeout_s / len(areas)) * 0.99
        assert p.update(t, a, surge) is None


@pytest.mark.parametrize("buffers", [2, 3, HISTORY])
def test_stale_buffers_cycling_are_frozen(buffers: int) -> None:
    # A driver stuck re-sending its ring: every frame differs from the last, none is new.
    f = FrozenFrames(0.02)
    ring = [_scene(seed) for seed in range(buffers)]
    for n in range(40):
        f.add(ring[n % buffers], n / 30)
    assert f.frozen_for(40 / 30) == pytest.approx((40 - buffers) / 30)
    assert f.last_diff == 0.0


def test_a_cycle_longer_than_the_history_is_not_seen() -> None:
    # The bound of the check, said by a test: HISTORY earlier frames, no more.
    f = FrozenFrames(0.02)
    ring = [_scene(seed) for seed in range(HISTORY + 1)]
    for n in range(40):
        f.add(ring[n % len(ring)], n / 30)
        assert f.frozen_for(n / 30) == 0.0


def test_a_live_sensor_matches_none_of_its_earlier_frames() -> None:
    f = FrozenFrames(0.02)
    img = _scene()
    rng = np.random.default_rng(3)
    for n in range(3 * HISTORY):  # a still scene, noise σ = 1 level
        f.add(np.clip(img + rng.normal(0.0, 1.0, img.shape), 0, 255).astype(np.uint8), n / 30)
        assert f.frozen_for(n / 30) == 0.0
    assert f.last_diff is not None and f.last_diff > 4 * f.max_diff
