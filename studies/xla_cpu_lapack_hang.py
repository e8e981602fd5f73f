"""A minimal, MJX-free reproduction of the XLA CPU hang that bounds full-body batches on a CPU.

jaxlib's CPU LAPACK kernels (Cholesky, triangular solve, LU, QR) split a batch over XLA's
intra-op thread pool once batch x per-matrix work reaches 200,000 (Cholesky: n^3/3) and then
block their pool thread until the pieces finish. When every pool thread blocks so at once
(several independent factorisations in flight, as in a vmapped ``mjx.step`` or the IK), no
thread is left to run the pieces: the program never finishes and uses no CPU. Seen with
jaxlib 0.10.2 on a 2-core machine (gdb: both ``tf_XLAEigen`` threads in
``jax::ParallelBatchMap`` under ``lapack_spotrf_ffi``, waiting on a ``BlockingCounter``).

    python studies/xla_cpu_lapack_hang.py              # both cases, 60 s each
    python studies/xla_cpu_lapack_hang.py --case 30 128 8

Each case runs in a subprocess with a timeout and prints ``ran`` or ``HUNG``. The defaults:
n = 30, 8 independent factorisations per loop iteration, batch 22 (work 22 x 9,000 below the
threshold: runs inline) and batch 128 (above it: hung on 2 cores). capjax keeps its CPU
programs below the threshold (``capjax.parallel.check_cpu_lapack``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

CHILD = """
import sys, jax, jax.numpy as jnp
n, b, k = map(int, sys.argv[1:4])
def body(c):
    i, a = c
    ls = [jax.scipy.linalg.cho_factor(a + j * jnp.eye(n))[0] for j in range(k)]
    s = sum(ls)
    return i + 1, a + 1e-6 * jnp.einsum('bij,bkj->bik', s, s)
a = jnp.eye(n)[None].repeat(b, 0) * 2.0
out = jax.jit(lambda a: jax.lax.while_loop(lambda c: c[0] < 20, body, (0, a)))(a)
jax.block_until_ready(out)
"""


def run_case(n: int, batch: int, k: int, timeout: float) -> str:
    try:
        r = subprocess.run([sys.executable, "-c", CHILD, str(n), str(batch), str(k)],
                           timeout=timeout, capture_output=True, text=True)
    except subprocess.TimeoutExpired:
        return "HUNG"
    return "ran" if r.returncode == 0 else f"failed ({r.stderr.strip().splitlines()[-1]})"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", nargs=3, type=int, action="append", metavar=("N", "BATCH", "K"),
                    help="matrix size, batch, independent factorisations (repeatable)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per case")
    a = ap.parse_args(argv)
    import jax
    print(f"jax {jax.__version__}, {jax.devices()[0].platform}; threshold 200,000")
    for n, batch, k in a.case or [(30, 22, 8), (30, 128, 8)]:
        work = batch * (n ** 3 // 3)
        print(f"n {n}, batch {batch}, {k} factorisations: work {work:,} "
              f"({'above' if work >= 200_000 else 'below'}): {run_case(n, batch, k, a.timeout)}",
              flush=True)


if __name__ == "__main__":
    main()
