"""Forward-mode-only functions: reverse mode fails at once with a capjax error.

JAX cannot transpose a ``while_loop`` (MJX's constraint solver iterates in one), so
``jax.grad`` of the full-body rollout used to fail with JAX's raw while_loop message, and
only after the forward pass had been traced and compiled (minutes). The wrapper looks at
its inputs when it is called: a reverse-mode tracer among them (``jax.grad``/``vjp``/
``jacrev``/``linearize``, also under ``vmap`` or ``jit``) raises
:class:`~capjax.errors.GradientModeError` before the rollout is traced; forward mode
(``jax.jvp``, ``jax.jacfwd``) and plain calls pass through unchanged.
"""

from __future__ import annotations

import functools

import jax


def _is_reverse_tracer(x) -> bool:
    from jax._src.interpreters import ad, batching
    from jax._src.interpreters import partial_eval as pe
    seen = 0
    while isinstance(x, jax.core.Tracer) and seen < 64:  # through nested transformations
        seen += 1
        if type(x).__name__ == "LinearizeTracer":  # jax's direct linearize (grad, vjp)
            return True
        if isinstance(x, ad.JVPTracer):
            if isinstance(x.tangent, pe.JaxprTracer):  # linearize by jvp + partial eval
                return True
            x = x.primal
        elif isinstance(x, batching.BatchTracer):
            x = x.val
        else:
            x = getattr(x, "primal", getattr(x, "val", None))
    return False


def forward_mode_only(fn, what: str):
    """``fn`` that raises GradientModeError when called under reverse-mode autodiff."""
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        if any(_is_reverse_tracer(x) for x in jax.tree_util.tree_leaves((args, kwargs))):
            from capjax.errors import GradientModeError
            raise GradientModeError(
                f"{what}: reverse-mode differentiation (jax.grad, jax.vjp, jax.jacrev) is "
                f"not supported through MJX's constraint solver (a lax.while_loop, which JAX "
                f"cannot transpose); use forward mode: jax.jvp for one direction or "
                f"jax.jacfwd for the gradient (one JVP per parameter), as capjax tune does "
                f"for plant 'mjx'")
        return fn(*args, **kwargs)
    return wrapped
