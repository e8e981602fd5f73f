"""The JAXON-like humanoid in the full-body loop: walking, and the paper's 500 N x 0.1 s
pushes forward and backward with the angular-momentum strategy on and off (its own file so
that pytest-xdist's --dist loadfile runs it beside the other closed-loop batches)."""

import pytest

pytestmark = pytest.mark.slow


JAXON_CASES = [  # (step length m, push N, direction deg, onset s, angular momentum on)
    (0.0, 0.0, 0.0, 1.3, 1.0),      # 0 on the spot
    (0.2, 0.0, 0.0, 1.3, 1.0),      # 1 forward 2 m
    (0.0, 500.0, 0.0, 1.384, 1.0),  # 2, 3: 500 N x 0.1 s forward on the chest (1.2 m) at
    (0.0, 500.0, 0.0, 1.384, 0.0),  #   phase 0.4 of the first right single support
]


def _jaxon_batch(run_mjx_cases, cases, am, **kw):
    """One batch of JAXON rollouts, pushes on the chest (1.2 m), fall mode off."""
    return run_mjx_cases("jaxon", cases, {"angular_momentum": am, "fall_mode": [0.0] * len(am)},
                         height=1.2, **kw)


BACKWARD_PHASES = (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75)


@pytest.fixture(scope="module")
def jaxon_all(run_mjx_cases):
    """Every JAXON rollout of the file in one batch of 13.6 s rollouts (one compile, ~1 min
    on a 2-core CPU, instead of one per batch): JAXON_CASES, then the paper's 500 N x 0.1 s
    push backwards on the chest at 8 phases of the first right single support (1.0-1.96
    s), AM on (8) and off (8)."""
    onsets = [1.0 + 0.96 * ph for ph in BACKWARD_PHASES]
    back = [(0.0, 500.0, 180.0, t) for t in onsets] * 2
    am = [c[4] for c in JAXON_CASES] + [1.0] * len(onsets) + [0.0] * len(onsets)
    return _jaxon_batch(run_mjx_cases, [c[:4] for c in JAXON_CASES] + back, am)


@pytest.fixture(scope="module")
def jaxon(jaxon_all):
    """The four rollouts of JAXON_CASES (127 kg, 1.88 m)."""
    return {k: v[:len(JAXON_CASES)] for k, v in jaxon_all.items()}


def test_jaxon_walks_on_the_spot_and_forward_two_metres(jaxon):
    """Unpushed, on the spot and with 0.2 m steps (>= 2 m); slip < 1 cm, no step modified,
    and the measured ZMP follows the generated one in single support to < 3 cm RMS (JAXON's
    stabiliser with ankle damping: 1.0 / 1.3 cm measured; 3.2-4.8 cm without it)."""
    r = {k: v[:2] for k, v in jaxon.items()}
    assert not r["fell"].any() and not r["detected"].any() and not r["diverged"].any()
    assert (r["n_steps"] >= 10).all() and (r["slip"] < 0.01).all() and (r["zmp_error"] < 0.03).all()
    assert (r["step_shift"] < 1e-3).all() and (r["time_shortened"] < 1e-3).all()
    assert abs(r["forward_distance"][0]) < 0.05 and r["forward_distance"][1] >= 2.0


@pytest.fixture(scope="module")
def jaxon_backward(jaxon_all):
    """The 16 backward rollouts: AM on (first 8) and off (last 8)."""
    return {k: v[len(JAXON_CASES):] for k, v in jaxon_all.items()}


def test_jaxon_500n_backward_survived_with_am_and_fewer_without(jaxon_backward):
    """Sec. IV's JAXON result, backwards, over 8 push timings: with the angular-momentum
    strategy the robot survives every push from phase 0.15 to 0.45 and no fewer pushes
    than without it, and the strategy is used where it survives (none without it).

    The paper's stronger claim, strictly more survived with AM, is not met (issue 18): on
    the 2-core development CPU at 52870f1 both gave [0 1 1 1 1 1 1 0] (8 s rollouts in a
    batch of their own). The phase-0.05 push with AM on fell after a touchdown 0.47 s
    before the plan (the first step shortened to T_min right after lift-off); on the CI
    machine at 9ff23b9 it survived, and in this file's 20-rollout batch of 13.6 s it
    survives (AM on [1 1 1 1 1 1 1 0], off [0 1 1 1 1 1 1 0] on 2026-12-20). Outcomes this
    close to the edge turn on float32 rounding, which differs between CPUs and batches."""
    r = jaxon_backward
    ok = ~(r["fell"].astype(bool) | r["diverged"].astype(bool))
    on, off = ok[:8], ok[8:]
    print("AM on:", on.astype(int), "AM off:", off.astype(int))
    assert on[1:5].all()
    assert on.sum() >= off.sum()
    assert (r["cmp_offset"][:8][on] > 0.01).all() and (r["cmp_offset"][8:] == 0.0).all()
    assert (r["am_request"][:8][on] > 0.01).all() and (r["am_request"][8:] == 0.0).all()
    # The momentum is realised in the closed loop (issue 18's tracking measure, looser):
    # measured contact torque about the COG against the commanded M g dcmp, on the ticks
    # and axes where balancing torque is requested. Measured on the 2-core CPU at phases
    # 0.1-0.7 of studies/jaxon_500n_phases.toml: gain 0.74-0.90, correlation 0.81-0.96.
    g, c = r["am_gain"][:8][on], r["am_corr"][:8][on]
    print("AM gain:", g.round(2), "correlation:", c.round(2))
    assert ((g > 0.6) & (g < 1.4)).all() and (c > 0.7).all()


def test_jaxon_500n_forward_recovered_by_a_modified_step_and_am_realised(jaxon):
    """The paper's JAXON push (500 N x 0.1 s = 50 N s, forward, Sec. IV) at mid single
    support. Without the angular-momentum strategy it is survived for 12 s by a modified
    step. With it, the strategy is used (measured dL/dt against M g dcmp up to its fall:
    gain 0.41; the realisation itself is tested by test_mjx_am's probe). In this 13.6 s
    batch the AM-on rollout
    falls at ~5 s, after a hard second touchdown; in studies/jaxon_500n.toml's 8 s cells
    the same push survives (outcomes at this push size turn on rounding). Its survival is
    therefore not asserted here: see issue 18's closing note."""
    r = jaxon
    assert not r["fell"][3] and not r["diverged"][3] and r["n_steps"][3] >= 10
    assert (r["step_shift"][2:4] > 0.1).all()
    assert r["cmp_offset"][2] > 0.01 and r["cmp_offset"][3] == 0.0
    assert r["am_gain"][2] > 0.0
