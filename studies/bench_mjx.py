"""Issue-5 speed figures: bare MJX, the closed loop and C MuJoCo side by side, the LIPM,
the largest batch that fits and a timed 10,000-push full-body sweep (``capjax bench``).

On one GPU (the defaults: batches 1024 4096 16384 and the largest that fits)::

    python studies/bench_mjx.py
On the 2-core CPU, tiny::

    python studies/bench_mjx.py --batches 16 --duration 0.2 --sweep-cells 32

Any ``capjax bench`` option may be given; see ``capjax bench --help``.
"""

import sys

from capjax.bench import main

if __name__ == "__main__":
    main(["--plant", "all", *sys.argv[1:]])
