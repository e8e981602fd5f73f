"""Quasi-random axes (``random = {low, high, method = "sobol" | "lhs"}``): one joint design
of the table's random axes, stratified as the method promises, seeded, named in results."""

import numpy as np
import pytest

from capjax.errors import ConfigError
from capjax.sweep import load_spec

SPEC = """
plant = "lipm"
seed = 4
[push]
magnitude = 100.0
[axes]
t_min = {random = {low = 0.4, high = 0.8, method = "M"}, num = 16}
"stride_limits.forward" = {random = {low = 0.2, high = 0.4, method = "M"}, num = 16}
"""


def _design(method, seed=4):
    s = load_spec(SPEC.replace('"M"', f'"{method}"').replace("seed = 4", f"seed = {seed}"))
    g = s.grid()
    p, _ = g.inputs(np.arange(g.n_cells))
    u = np.stack([(p.t_min - 0.4) / 0.4, (p.stride_limits.forward - 0.2) / 0.2], axis=1)
    return g, u


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_quasi_random_axes_are_stratified_and_seeded(method):
    g, u = _design(method)
    assert g.dims == ("sample",) and g.shape == (16,)
    assert np.all((u >= 0) & (u < 1))
    # both: every axis alone has one point in each of the 16 strata of [low, high)
    for j in range(2):
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * 16)), np.arange(16))
    if method == "sobol":  # a (0, m, 2) net: one point per 4 x 4 square too
        cells = np.floor(u[:, 0] * 4) * 4 + np.floor(u[:, 1] * 4)
        np.testing.assert_array_equal(np.sort(cells), np.arange(16))
    np.testing.assert_array_equal(_design(method)[1], u)          # reproducible
    assert np.abs(_design(method, seed=5)[1] - u).max() > 1e-3    # the seed scrambles
    assert g.coords()["t_min"][2]["sampling"] == {"sobol": "scrambled Sobol sequence",
                                                  "lhs": "Latin hypercube"}[method]


def test_uniform_draws_are_not_stratified_and_bad_methods_are_errors():
    _, u = _design("uniform")
    assert len(np.unique(np.floor(u[:, 0] * 16))) < 16  # (this seed: a stratum twice)
    with pytest.raises(ConfigError, match="random.method = 'halton' is unknown: allowed "
                                          "methods are 'uniform', 'sobol', 'lhs'"):
        _design("halton")
    text = SPEC.replace('"M"', '"sobol"', 1).replace('"M"', '"lhs"')
    with pytest.raises(ConfigError, match="give them the same random.method"):
        load_spec(text)


GIVEN = """
plant = "lipm"
[push]
magnitude = 100.0
[axes]
direction = {values = [0.0, 90.0]}
t_min = {samples = [0.5, 0.6, 0.5]}
"stride_limits.forward" = {samples = [0.3, 0.3, 0.25]}
"""


def test_a_design_given_point_by_point_is_zipped_into_samples():
    g = load_spec(GIVEN).grid()
    assert g.dims == ("direction", "sample") and g.shape == (2, 3)
    p, _ = g.inputs(np.arange(g.n_cells))
    # C order: direction outer, sample inner; the samples' values repeat as given
    np.testing.assert_allclose(p.t_min, [0.5, 0.6, 0.5] * 2)
    np.testing.assert_allclose(p.stride_limits.forward, [0.3, 0.3, 0.25] * 2)
    assert g.coords()["t_min"][2]["sampling"] == "given samples"
    # zipped with drawn axes of the same length, in one sample dimension
    s = load_spec(GIVEN + 't_max = {random = {low = 1.5, high = 2.0}, num = 3}\n')
    assert s.grid().shape == (2, 3)


@pytest.mark.parametrize("design, needle", [
    ("[0.3, 0.25]", r"must have the same num \(or number of samples\)"),
    ("[]", r"axes.stride_limits.forward: empty design"),
    ('[0.3, "x", 0.25]', r"axes.stride_limits.forward.samples\[1\]"),
])
def test_bad_given_samples_are_errors_naming_the_axis(design, needle):
    with pytest.raises(ConfigError, match=needle):
        load_spec(GIVEN.replace("[0.3, 0.3, 0.25]", design))
