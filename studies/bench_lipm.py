"""Closed-loop controller steps per second of the LIPM plant at several batch sizes
(``capjax bench --plant lipm``): compile time, run time, controller ticks per second and
memory per rollout per batch size on the default JAX device (on a CPU the batch is sharded
over one host device per core). Example::

    python studies/bench_lipm.py --batches 1024 4096 16384
"""

import sys

from capjax.bench import main

if __name__ == "__main__":
    main(["--plant", "lipm", *sys.argv[1:]])
