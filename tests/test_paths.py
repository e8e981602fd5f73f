"""Dotted parameter paths (capjax.paths): the walker of sweep axes and tuning."""

import pytest

import capjax as cj
from capjax import sweep
from capjax.paths import get_path, leaf_paths, replace_path


def test_get_and_replace_nested_and_tuple_paths():
    p = cj.ControllerParams()
    q = replace_path(p, "stride_limits.forward", 0.3)
    assert get_path(q, "stride_limits.forward") == 0.3
    assert q.stride_limits.backward == p.stride_limits.backward and q.t_min == p.t_min
    assert get_path(replace_path(p, "t_min", 0.6), ["t_min"]) == 0.6
    n = len(p.am_inertia)
    assert replace_path(p, "am_inertia", 2.0).am_inertia == (2.0,) * n  # every entry
    one = replace_path(p, "am_inertia.1", 3.0).am_inertia
    assert one[1] == 3.0 and one[:1] == p.am_inertia[:1]
    assert get_path(p, "am_inertia.0") == p.am_inertia[0]
    with pytest.raises(AttributeError):
        get_path(p, "stride_limits.sideways")


def test_leaf_paths_are_the_sweepable_params():
    paths = leaf_paths(cj.ControllerParams())
    assert paths == sweep.param_paths()
    assert {"t_min", "stride_limits.forward", "sole.rear", "am_inertia", "am_inertia.0",
            "strategies.angular_momentum"} <= set(paths)
    p = cj.ControllerParams()
    for path in paths:  # every path reads back what was written
        assert get_path(replace_path(p, path, 0.123), path) in (0.123, (0.123,) * len(p.am_inertia))
