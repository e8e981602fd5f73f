"""The IK's LM solve alone: batched n x n SPD systems (n = CHIDORI's nv, 20) solved by each
of ``capjax.wholebody.ik.LINSOLVES`` side by side in one run on the default device, with
compile time, solves per second and the largest difference from LAPACK's answer. This is
the cost that ``[simulation] ik_linsolve`` chooses between (two solves per LM iteration,
two iterations per control tick). Example::

    python studies/bench_linsolve.py --batches 16384 65536
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from capjax import results
from capjax.wholebody import ik


def _systems(batch: int, n: int, dtype):
    """SPD systems shaped like the LM step's: J^T W J + lambda I, J with 2n rows."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(batch, 2 * n, n))
    H = np.einsum("bki,bkj->bij", a, a) + 1e-2 * np.eye(n)
    b = rng.normal(size=(batch, n))
    return jnp.asarray(H, dtype), jnp.asarray(b, dtype)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1024])
    ap.add_argument("--n", type=int, default=20, help="system size (CHIDORI: nv = 20)")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    print(f"device: {results._device_string(jax.devices()[:1])}; jax {jax.__version__}; "
          f"{np.dtype(dtype).name}; n = {args.n}")
    print(f"{'batch':>8} {'linsolve':>9} {'compile s':>10} {'solves/s':>14} "
          f"{'x lapack':>9} {'max |dx| vs lapack':>19}")
    for batch in args.batches:
        H, b = _systems(batch, args.n, dtype)
        ref, rate0 = None, None
        for name in ik.LINSOLVES:
            f = jax.jit(jax.vmap(ik._LINSOLVES[name]))
            t0 = time.perf_counter()
            f = f.lower(H, b).compile()
            t_compile = time.perf_counter() - t0
            x = f(H, b).block_until_ready()
            t0 = time.perf_counter()
            for _ in range(args.repeats):
                x = f(H, b)
            x.block_until_ready()
            rate = batch * args.repeats / (time.perf_counter() - t0)
            ref = x if ref is None else ref
            rate0 = rate if rate0 is None else rate0
            err = float(jnp.max(jnp.abs(x - ref)))
            print(f"{batch:>8} {name:>9} {t_compile:>10.2f} {rate:>14,.0f} "
                  f"{rate / rate0:>9.2f} {err:>19.2e}", flush=True)


if __name__ == "__main__":
    main()
