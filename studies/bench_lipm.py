"""Closed-loop controller steps per second of the LIPM plant at several batch sizes.

Same as ``capjax bench``: one line per batch size with compile time, run time and
controller steps/s (rollouts x ticks / run time) on the default JAX device; on a CPU the
batch is sharded over one host device per core. Example::

    python studies/bench_lipm.py --batches 1024 4096 16384
"""

from capjax.bench import main

if __name__ == "__main__":
    main()
