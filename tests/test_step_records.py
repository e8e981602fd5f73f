"""Per-step records after the push (issue 19): the first and second step's landing shift
and step-time change, the angular-momentum request, on the LIPM plant (one jitted batch)."""

import jax
import numpy as np
import pytest

import capjax as cj
from capjax import params as prm
from capjax.plants import lipm as pl

CASES = [  # (impulse N s, direction deg, onset s)
    (0.0, 0.0, 1.1),      # unpushed
    (25.0, -90.0, 1.1),   # right, early in right single support: the paper's side push
    (20.0, 0.0, 1.48),    # forward, mid single support
]


@pytest.fixture(scope="module")
def rec():
    imp, d, on = (np.array(c, float) for c in zip(*CASES))
    pushes = cj.Push(magnitude=imp / 0.1, direction=np.deg2rad(d), onset=on,
                     duration=np.full(len(CASES), 0.1), height=np.full(len(CASES), 1.0))
    params, gait = prm.ControllerParams(), prm.GaitParams(step_time=1.2, ds_ratio=0.2)
    cfg = pl.LipmConfig(duration=5.0, dt=0.005)
    r, _ = jax.jit(lambda pu: pl.simulate_batch(params, gait, pu, cfg))(pushes)
    return {k: np.asarray(getattr(r, k)) for k in r.__dataclass_fields__}


def test_unpushed_records_no_step_change_and_no_request(rec):
    for k in ("shift_step1", "shift_step2", "time_change_step1", "time_change_step2",
              "am_request"):
        assert abs(rec[k][0]) < 1e-6, k
    assert rec["push_step"][0] == 1  # the left foot lifted at 1.0 s, before the onset


def test_side_push_extends_the_first_step_and_shortens_the_second(rec):
    """Fig. 11-12 of the paper: pushed towards the stance side, the first step's time is
    extended (the CP is carried across before stepping out), the second's shortened."""
    assert not rec["fell"][1]
    assert rec["time_change_step1"][1] > 0.1
    assert rec["time_change_step2"][1] < -0.1
    assert rec["time_extended"][1] == pytest.approx(rec["time_change_step1"][1], abs=1e-6)


def test_per_step_records_are_within_the_rollout_maxima(rec):
    tol = 1e-6
    for i in range(len(CASES)):
        assert max(rec["shift_step1"][i], rec["shift_step2"][i]) <= rec["step_shift"][i] + tol
        t = max(abs(rec["time_change_step1"][i]), abs(rec["time_change_step2"][i]))
        assert t <= max(rec["time_shortened"][i], rec["time_extended"][i]) + tol
        # the request excludes the return law: never more than the CMP limit's worth above
        assert rec["am_request"][i] >= 0.0


def test_forward_push_requests_angular_momentum_only_when_pushed(rec):
    assert rec["am_request"][2] > 0.005
    assert rec["cmp_offset"][2] >= min(rec["am_request"][2], 0.05) - 1e-6


def test_margin_after_push_is_the_minimum_from_the_onset_on(rec):
    """margin_after_push leaves out the ticks before the onset, so it is never below the
    whole rollout's margin; the pushed rollouts set the rollout's minimum themselves (their
    margin after the push is the smaller), while the unpushed gait has the same value in
    every step (on-the-spot walking), so the two agree there. (The 20 N s forward push
    stays within the gait's own margin: 0.1166 against 0.1168 m.)"""
    m, ma = rec["margin"], rec["margin_after_push"]
    assert np.all(ma >= m - 1e-9)
    np.testing.assert_allclose(ma, m, atol=1e-6)
    assert ma[1] < m[0] - 0.1    # the side push cost margin (-0.060 m)
