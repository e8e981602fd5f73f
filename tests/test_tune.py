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


# ---- objective "boundary": the recoverable impulse J*, differentiated implicitly ----------

BSPEC = """
name = "tiny_boundary"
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
direction = {values = [0.0, -90.0]}
[tune]
steps = 2
objective = "boundary"
learning_rate = 0.1
popsize = 3
[tune.boundary]
low = 0.0
high = 100.0
iterations = 30
[tune.params]
"stride_limits.forward" = {low = 0.15, high = 0.5, cost = 2.0}
"t_min" = {low = 0.3, high = 0.8}
"""


@pytest.fixture(scope="module")
def bproblem():
    return tune.Problem.cached(tune.load_tune_spec(BSPEC))


def test_boundary_gradient_matches_finite_differences_of_the_bisected_boundary(bproblem):
    """dJ*/dtheta = -(dm/dtheta) / (dm/dJ) at the bisected zero of the margin after the
    push, against central differences of J* itself (30 halvings of 100 N s + a secant step:
    J* to ~1e-7 N s), per cell and parameter; and d loss / d u against differences of the
    loss (the mean over cells and the linear cost)."""
    theta = np.array([0.35, 0.5])
    J, flags, dJ, m = bproblem.boundaries(theta[None], grad=True)
    assert not any(f.any() for f in flags.values())
    assert np.all(np.abs(m) < 1e-6)                 # the secant step found the crossing
    assert np.all((J > 5.0) & (J < 95.0))
    assert np.abs(dJ).max() > 1.0                   # N s per m (or per s): not flat
    for k, h in enumerate((1e-4, 1e-4)):
        e = np.eye(2)[k] * h
        fd = (bproblem.boundaries((theta + e)[None])[0][0]
              - bproblem.boundaries((theta - e)[None])[0][0]) / (2 * h)
        np.testing.assert_allclose(dJ[:, k], fd, rtol=2e-2, atol=2e-2)
    u = bproblem.u0()
    loss, g, aux = bproblem.loss_and_grad(u)
    assert aux["objective"] == pytest.approx(float(J.mean()), rel=1e-9)
    assert aux["cost"] == pytest.approx(2.0 * 0.35)
    assert loss == pytest.approx(aux["cost"] - aux["objective"])
    fd = [(bproblem.loss_and_grad(u + d)[0] - bproblem.loss_and_grad(u - d)[0]) / 2e-4
          for d in np.eye(2) * 1e-4]
    np.testing.assert_allclose(g, fd, rtol=2e-2, atol=2e-2)


def test_boundary_softmin_reduce():
    p = tune.Problem.cached(tune.load_tune_spec(BSPEC))
    object.__setattr__(p.spec, "boundary", tune.BoundarySettings(reduce="softmin",
                                                                 temperature=2.0))
    try:
        J = np.array([[10.0, 20.0, 14.0]])
        val, w = p._reduce(J)
        want = -2.0 * math.log(np.mean(np.exp(-J[0] / 2.0)))
        assert val[0] == pytest.approx(want, rel=1e-12)
        assert 10.0 - 1e-9 <= val[0] <= J.mean()
        np.testing.assert_allclose(w.sum(), 1.0)
        eps = 1e-6  # the weights are d softmin / d J*_c
        fd = [(p._reduce(J + np.eye(3)[c] * eps)[0][0] - val[0]) / eps for c in range(3)]
        np.testing.assert_allclose(w[0], fd, rtol=1e-4)
    finally:
        object.__setattr__(p.spec, "boundary", tune.load_tune_spec(BSPEC).boundary)


def test_adam_and_cmaes_on_the_boundary_objective(tmp_path):
    text = BSPEC.replace("iterations = 30", "iterations = 8")
    spec = tune.load_tune_spec(text)
    ds = tune.run_tune(spec, progress=False)
    assert ds.attrs["method"] == "adam" and len(ds["iteration"]) == 3
    assert ds["objective"].values[-1] > ds["objective"].values[0]    # a larger region
    per_step = 2 * (8 + 1 + 2)
    np.testing.assert_array_equal(ds["rollouts"].values, per_step * np.arange(1, 4))
    assert ds["loss"].attrs["units"] == "N s"
    budget = int(ds["rollouts"].values[-1])
    cm = tune.run_tune(spec, method="cmaes", budget=budget, progress=False)
    r = cm["rollouts"].values
    assert r[-1] <= budget and np.all(np.diff(r) == 3 * 2 * 8) and len(r) >= 2
    assert np.all(np.diff(cm["loss"].values) <= 0)                    # the best so far
    assert np.all(np.isnan(cm["grad"].values))
    lo, hi = cm["low"].values, cm["high"].values
    assert np.all((cm["value"].values >= lo) & (cm["value"].values <= hi))
    back = results.load_results(results.save_results(cm, tmp_path / "cm.nc"))
    assert back.attrs["method"] == "cmaes"


def _bedit(old, new):
    assert old in BSPEC
    return BSPEC.replace(old, new)


@pytest.mark.parametrize("text,match", [
    (_bedit('direction = {values = [0.0, -90.0]}',
            'direction = {values = [0.0]}\nimpulse = {values = [10.0]}'),
     "bisects the impulse"),
    (_bedit("high = 100.0", "high = 0.0"), "0 <= low < high"),
    (_bedit("iterations = 30", "iterations = 0"), r"must be in \[1, 40\]"),
    (_bedit("iterations = 30", 'reduce = "max"'), "tune.boundary.reduce = 'max'"),
    (_bedit("iterations = 30", "tol = 0.5"), "tol"),
    (_bedit('objective = "boundary"', 'objective = "boundary"\nmargin = "late"'),
     "tune.margin = 'late'"),
    (_bedit('objective = "boundary"', 'objective = "mean"'), "only with tune.objective"),
    (_bedit('objective = "boundary"', 'objective = "boundary"\nmargin = "fall"'),
     'needs tune.objective = "boundary" and plant = "mjx"'),
    (_bedit('objective = "boundary"', 'objective = "boundary"\nmargin = "rollout"'),
     "holds the gait before the push"),
    (_bedit("popsize = 3", "popsize = 1"), "tune.popsize = 1 must be >= 2"),
    (_bedit("popsize = 3", 'method = "bfgs"'), "tune.method = 'bfgs'"),
    (_bedit("popsize = 3", "sigma = 2.0"), r"tune.sigma = 2.0 must be in \(0, 1\]"),
])
def test_bad_boundary_specs(text, match):
    with pytest.raises(ConfigError, match=match):
        tune.load_tune_spec(text)


def test_cmaes_needs_the_boundary_objective(spec):
    with pytest.raises(ConfigError, match="needs tune.objective"):
        tune.run_tune(spec, method="cmaes", progress=False)
