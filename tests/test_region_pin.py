"""Regression pins of the LIPM default study (capjax/data/default_lipm.toml).

The golden values below are not derived from theory (the LIPM closed-form checks are in
test_lipm.py and test_sweep.py): they are what the code gave on 2026-12-18 (commit
9ff23b9, CPU, before the sweep package split of issue 23), computed once with exactly the
calls of these tests and written here, so that a refactor that changes a result fails.
A float32 push on the recoverable boundary may flip on another platform, so each value
may move by one grid step (the grid) or one final bracket (the bisection), no more.

One LipmConfig (the spec's: dt 5 ms, 5 s) and one chunk size (64 cells) for the whole
file: one compilation.
"""

import copy

import numpy as np
import pytest

from capjax import results, sweep

CHUNK = 64

#: Largest recoverable impulse (N s) per direction of the default study's grid
#: (``results.boundary_from_grid``, what region.png draws from the grid), directions
#: -180, -165, ..., 165 deg, pushes at mid first right / first left single support.
GRID_REGION = {
    "right": [54, 54, 42, 30, 24, 24, 24, 24, 24, 30, 48, 66,
              78, 84, 90, 72, 60, 54, 54, 54, 60, 72, 60, 60],
    "left": [54, 60, 60, 72, 60, 54, 54, 54, 60, 72, 90, 84,
             78, 66, 48, 30, 24, 24, 24, 24, 24, 30, 42, 54],
}
GRID_STEP = 6.0  # N s: impulse = {start = 6, stop = 96, num = 16}

#: run_boundary's ``max_impulse`` (N s) of the default study's [boundary] on 5 of its
#: directions: [direction][support (right, left)][strategy_set (zmp, position, full)].
BOUNDARY_DIRECTIONS = [-180.0, -90.0, 0.0, 45.0, 90.0]
BOUNDARY_MAX = [
    [[18.75, 31.6406, 57.4219], [18.75, 31.6406, 57.4219]],
    [[17.5781, 18.3594, 25.0], [18.75, 28.9062, 55.0781]],
    [[29.6875, 46.4844, 82.4219], [29.6875, 46.4844, 82.4219]],
    [[26.1719, 41.0156, 77.3438], [25.0, 26.1719, 35.5469]],
    [[18.75, 28.9062, 55.0781], [17.5781, 18.3594, 25.0]],
]


@pytest.fixture(scope="module")
def spec():
    return sweep.default_spec("lipm")


def test_default_lipm_grid_region(spec):
    ds = sweep.run_sweep(spec, chunk=CHUNK, progress=False)
    region = results.boundary_from_grid(ds)
    assert region.dims == ("direction", "support")
    np.testing.assert_array_equal(region["direction"], np.arange(-180.0, 166.0, 15.0))
    assert not ds["diverged"].any()
    for side, want in GRID_REGION.items():
        got = region.sel(support=side).values
        assert np.all(np.abs(got - np.asarray(want, float)) <= GRID_STEP), (side, got.tolist())
    # the sides mirror each other: a push at d on right support is one at -d on left
    right, left = region.sel(support="right").values, region.sel(support="left").values
    assert np.all(np.abs(right - np.roll(left[::-1], 1)) <= GRID_STEP)


def test_default_lipm_boundary(spec):
    raw = copy.deepcopy(dict(spec.raw))
    raw["boundary"]["axes"]["direction"] = {"values": BOUNDARY_DIRECTIONS}
    bs = sweep.load_spec(raw)
    b = bs.boundary
    step = (b.high - b.low) / 2 ** b.n_iter  # final bracket: 100 / 2^8 N s
    bd = sweep.run_boundary(bs, chunk=CHUNK, exact_chunk=True, progress=False)
    assert bd["max_impulse"].dims == ("direction", "support", "strategy_set")
    assert not bd["diverged"].any()
    assert not bd["recovers_at_high"].any() and not bd["falls_at_low"].any()
    got = bd["max_impulse"].values
    assert np.all(np.abs(got - np.asarray(BOUNDARY_MAX)) <= step + 1e-3), got.round(4).tolist()
    # the bracket is one bisection step above the largest recovered push
    np.testing.assert_allclose(bd["bracket"].values - got, step, atol=1e-9)
    # ablation: each added strategy recovers at least as much
    assert np.all(np.diff(got, axis=-1) >= 0)
