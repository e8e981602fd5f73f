"""Tuning by gradient: spec errors, the objective's closed forms, gradients against finite
differences (reverse and forward mode), a short Adam run, and ``capjax tune`` end to end."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from capjax import cli, results, tune
from capjax.errors import ConfigError

SPEC = """
name = "tiny_tune"
robot = "chidori"
plant = "lipm"
[simulation]
dt = 0.01
duration = 3.0
dtype = "float64"
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0, -90.0]}
impulse = {values = [12.0, 22.0]}
[tune]
steps = 6
learning_rate = 0.1
temperature = 0.01
[tune.params]
"stride_limits.forward" = {low = 0.15, high = 0.5, cost = 0.05}
"stride_limits.outward" = {low = 0.25, high = 0.5, cost = 0.05}
"t_min" = {low = 0.3, high = 0.8}
"""


@pytest.fixture(scope="module")
def spec():
    return tune.load_tune_spec(SPEC)


@pytest.fixture(scope="module")
def problem(spec):
    return tune.Problem.cached(spec)


def _edit(old, new):
    assert old in SPEC
    return SPEC.replace(old, new)


@pytest.mark.parametrize("text,match", [
    (SPEC.split("[tune]")[0], r"needs a \[tune\] table"),
    (_edit('"t_min" = {', '"t_max_step" = {'), "is not a parameter"),
    (_edit("low = 0.15, high = 0.5", "low = 0.5, high = 0.15"), "high > low"),
    (_edit('"t_min" = {low = 0.3, high = 0.8}', '"t_min" = {low = 0.6, high = 0.8}'),
     r"init = 0.5 .* must be in \[0.6, 0.8\]"),
    (_edit("temperature = 0.01", 'objective = "max"'), "tune.objective = 'max'"),
    (_edit("steps = 6", "steps = 0"), "tune.steps = 0 must be >= 1"),
    (_edit("learning_rate = 0.1", "learning_rate = -1.0"), "tune.learning_rate"),
    (_edit('"t_min" = {low = 0.3, high = 0.8}', '"t_min" = {low = 0.3}'), "needs 'high'"),
    (_edit("steps = 6", "stepz = 6"), "stepz"),
    (_edit('impulse = {values = [12.0, 22.0]}',
           'impulse = {values = [12.0]}\n"t_min" = {values = [0.4, 0.5]}'),
     "also a sweep axis"),
])
def test_bad_tune_specs(text, match):
    with pytest.raises(ConfigError, match=match):
        tune.load_tune_spec(text)


def test_objective_closed_forms():
    m = jnp.array([0.1, -0.05, 0.3, 7.0])
    w = jnp.array([1.0, 1.0, 1.0, 0.0])  # last: padding, ignored
    np.testing.assert_allclose(tune.objective(m, w, "mean"), (0.1 - 0.05 + 0.3) / 3, rtol=1e-12)
    tau = 0.02
    want = -tau * math.log(sum(math.exp(-x / tau) for x in (0.1, -0.05, 0.3)) / 3)
    np.testing.assert_allclose(tune.objective(m, w, "softmin", tau), want, rtol=1e-12)
    # a soft minimum: between the minimum and the mean, and -> the minimum as tau -> 0
    assert -0.05 <= float(tune.objective(m, w, "softmin", tau)) <= (0.35 / 3)
    np.testing.assert_allclose(tune.objective(m, w, "softmin", 1e-4), -0.05 + 1e-4 * math.log(3),
                               atol=1e-6)
    same = jnp.full(4, 0.2)
    np.testing.assert_allclose(tune.objective(same, jnp.ones(4), "softmin", tau), 0.2, rtol=1e-12)


def test_gradient_matches_finite_differences(problem):
    """d loss / d u of 6 pushed 3 s rollouts (reverse mode) against central differences."""
    u = problem.u0()
    loss, g, aux = problem.loss_and_grad(u)
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-3
    eps = 1e-6
    fd = []
    for k in range(len(u)):
        du = np.eye(len(u))[k] * eps
        fd.append((problem.loss_and_grad(u + du)[0] - problem.loss_and_grad(u - du)[0]) / (2 * eps))
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-8)
    # the cost term is linear: its part of the gradient is cost x box width
    assert aux["cost"] == pytest.approx(0.05 * 0.35 + 0.05 * 0.4)


def test_forward_mode_equals_reverse_mode(spec, problem):
    """The full body's forward-mode path (one JVP per parameter) on the LIPM."""
    fwd = tune.Problem(spec, mode="fwd")
    u = problem.u0() * 0.9 + 0.05
    l1, g1, _ = problem.loss_and_grad(u)
    l2, g2, _ = fwd.loss_and_grad(u)
    assert l1 == pytest.approx(l2, rel=1e-12)
    np.testing.assert_allclose(g1, g2, rtol=1e-9, atol=1e-12)


def test_mjx_refuses_reverse_mode():
    text = SPEC.replace('plant = "lipm"', 'plant = "mjx"').replace('dt = 0.01\n', '').replace(
        'dtype = "float64"\n', '')
    s = tune.load_tune_spec(text)
    with pytest.raises(ConfigError, match="forward-mode"):
        tune.Problem(s, mode="rev")


def test_run_tune_improves_and_stays_in_box(spec, tmp_path):
    ds = tune.run_tune(spec, progress=False)
    loss = ds["loss"].values
    assert len(loss) == spec.steps + 1
    assert loss.min() < loss[0] - 1e-3  # Adam made progress
    lo, hi = ds["low"].values, ds["high"].values
    assert np.all(ds["value"].values >= lo - 1e-12) and np.all(ds["value"].values <= hi + 1e-12)
    np.testing.assert_allclose(ds["value"].values[0], [0.35, 0.4, 0.5])
    best = tune.best_params(ds)
    assert set(best) == {"stride_limits.forward", "stride_limits.outward", "t_min"}
    back = results.load_results(results.save_results(ds, tmp_path / "tune.nc"))
    np.testing.assert_array_equal(back["value"].values, ds["value"].values)
    assert list(back["param"].values) == list(ds["param"].values)
    # the tuned.toml table is a valid [params] table of a sweep spec
    toml = tune.params_toml(best)
    from capjax import sweep
    s = sweep.load_spec(SPEC.split("[tune]")[0] + toml)
    assert s.params.stride_limits.forward == pytest.approx(best["stride_limits.forward"], abs=1e-6)


def test_cli_tune(tmp_path, capsys):
    p = tmp_path / "t.toml"
    p.write_text(SPEC)
    out = tmp_path / "out"
    assert cli.main(["tune", str(p), "--out", str(out), "--steps", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "worst training margin" in text and "rev-mode gradients" in text
    for f in ("tune.nc", "tuned.toml", "tune.png", "tune.pdf", "spec.toml"):
        assert (out / f).stat().st_size > 0, f
    assert cli.main(["tune", str(tmp_path / "missing.toml")]) == 2
