import os

import jax
import pytest

# Closed-form and finite-difference checks run in float64; rollouts choose their dtype
# through LipmConfig.dtype.
jax.config.update("jax_enable_x64", True)
# The command's persistent compilation cache (on by default for users) stays off in tests
# run in this process; test_cli's cache test turns it on in subprocesses of its own. (A
# cache shared by the session's tests was tried: no program is compiled alike by two
# files often enough to pay for writing every executable: 21:42 against 20:33.)
os.environ.setdefault("CAPJAX_COMPILE_CACHE", "off")
# Tests in this process run on one CPU device, as they were written (``import capjax``
# would ask for one per core); the commands the tests start in subprocesses keep capjax's
# default (every core), so the variable is set for the import only.
if "CAPJAX_CPU_DEVICES" not in os.environ:
    os.environ["CAPJAX_CPU_DEVICES"] = "1"
    import capjax  # noqa: E402,F401
    del os.environ["CAPJAX_CPU_DEVICES"]


@pytest.fixture(scope="session")
def params():
    import capjax as cj
    return cj.ControllerParams()


@pytest.fixture(scope="session")
def gait():
    import capjax as cj
    return cj.GaitParams()


def _run_mjx_cases(robot, cases, strategies, *, height, duration=13.6):
    """Full-body rollouts of ``robot`` in one compiled, vmapped batch (float32).

    cases: (step length m, push N, direction deg, onset s) per rollout, 0.1 s pushes at
    ``height`` m. strategies: {Strategies field: one value per case} (batched).
    Returns the MjxRecord fields as NumPy arrays, one entry per case (printed).
    """
    import jax.numpy as jnp
    import numpy as np

    import capjax as cj
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant(robot)
        roll = plant.rollout_fn(pm.MjxConfig(duration=duration))
        p = plant.default_params()
        p = p.replace(strategies=p.strategies.replace(
            **{k: jnp.asarray(v, jnp.float32) for k, v in strategies.items()}))
        axes = cj.batch_axes(p, *[f"strategies.{k}" for k in strategies])
        g = jax.tree_util.tree_map(lambda *x: jnp.asarray(x, jnp.float32),
                                   *[plant.default_gait(step_length=c[0]) for c in cases])
        n = len(cases)
        col = lambda j: jnp.asarray([c[j] for c in cases], jnp.float32)
        push = cj.Push(magnitude=col(1), direction=jnp.deg2rad(col(2)), onset=col(3),
                       duration=jnp.full(n, 0.1, jnp.float32),
                       height=jnp.full(n, height, jnp.float32))
        rec = jax.jit(jax.vmap(lambda pi, gi, qi: roll(pi, gi, qi)[0],
                               in_axes=(axes, 0, 0)))(p, g, push)
        out = {k: np.asarray(v) for k, v in vars(rec).items()}
    for i, c in enumerate(cases):
        print(c, {k: round(float(v[i]), 3) for k, v in out.items()})
    return out


@pytest.fixture(scope="session")
def run_mjx_cases():
    """:func:`_run_mjx_cases`, for the module-scoped closed-loop batches."""
    return _run_mjx_cases


# The slowest files first (seconds on the 2-core development CPU, 2026-12-20): pytest-xdist's
# ``--dist loadfile`` hands files to its workers in collection order, so the long
# compile-bound files starting last would leave one worker idle while the other finishes.
SLOW_FILES = ("test_devices.py", "test_terrain.py", "test_ik.py", "test_robots.py",
              "test_model_error.py", "test_mjx_gradient.py", "test_pushes.py",
              "test_sweep_mjx.py", "test_model_error_loop.py", "test_mjx_jaxon.py",
              "test_tune.py", "test_mjx_loop.py", "test_render.py", "test_bench.py",
              "test_notebooks.py", "test_signals.py", "test_cli.py", "test_sensing.py",
              "test_mjx_am.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(SLOW_FILES)}
    items.sort(key=lambda it: rank.get(it.path.name, len(SLOW_FILES)))  # (stable)
