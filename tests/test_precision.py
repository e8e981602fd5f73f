"""The full-body rollout asks for full float32 matmuls. On NVIDIA GPUs JAX's default float32
matmul is TF32, which broke the IK's normal equations (the default study on an H200
recovered 114 of 256 pushes instead of 202); a CPU has no TF32, so what can be checked here
is the program itself: every matmul in the traced rollout carries Precision.HIGHEST."""

import jax
import numpy as np
import pytest
from jax.extend import core as jcore

from capjax import sweep
from capjax.params import Push
from capjax.plants import mjx as pm


def _sub_jaxprs(v):
    if isinstance(v, jcore.ClosedJaxpr):
        yield v.jaxpr
    elif isinstance(v, jcore.Jaxpr):
        yield v
    elif isinstance(v, (tuple, list)):
        for x in v:
            yield from _sub_jaxprs(x)


def _dot_precisions(jaxpr, out):
    for e in jaxpr.eqns:
        if e.primitive.name == "dot_general":
            out.append(e.params["precision"])
        for v in e.params.values():
            for sub in _sub_jaxprs(v):
                _dot_precisions(sub, out)
    return out


@pytest.mark.filterwarnings("ignore:MjxConfig.standing_time")  # (a 5-tick trace only)
def test_every_matmul_of_the_full_body_rollout_is_full_precision():
    f32 = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), t)  # noqa: E731
    with jax.enable_x64(False):  # (the plant's float32, as sweeps run it)
        plant = sweep.mjx_plant("chidori")
        fn = plant.rollout_fn(pm.MjxConfig(duration=0.01))
        closed = jax.make_jaxpr(fn)(f32(plant.default_params()), f32(plant.default_gait()),
                                    f32(Push(magnitude=10.0)))
    precisions = _dot_precisions(closed.jaxpr, [])
    assert len(precisions) > 50  # the IK, the estimator and the physics are all in there
    highest = (jax.lax.Precision.HIGHEST, jax.lax.Precision.HIGHEST)
    assert all(p == highest for p in precisions), set(map(str, precisions))
