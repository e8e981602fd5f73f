"""Per-tick trajectories of chosen cells of a full-body sweep, side by side, to see what
the robot did (contacts, sole loads and speeds, swing reference, COM height, root tilt,
momentum-task level) where a record says slip, an early touchdown or a false alarm.

    python studies/fullbody_trajectories.py RESULTS.nc DIRECTION:IMPULSE [...] \
        [--save traj.npz] [--from 2.2 --to 3.2 --every 0.02] [--set simulation.X=V ...]
    python studies/fullbody_trajectories.py RESULTS.nc \
        direction=0,phase=0.3,strategies.angular_momentum=1 [...]   # any axes by name

(an axis a cell does not name is read at its first value).

Runs the cells in one vmapped, jitted rollout of the sweep's own plant config (its spec in
results.nc, ``--set`` overrides on top), prints each cell's record (fell, detected, slip,
touchdown error) and a table every ``--every`` s between ``--from`` and ``--to``: support
side, landed, step time and planned touchdown, contacts, sole normal forces (N), sole
horizontal speeds (m/s), the swing reference, COM height, root tilt and the momentum
task's blend level. A hop shows as both sole forces 0 with the COM rising; a slide as the
support sole's speed above ~0.1 m/s while it carries load. ``--save`` keeps every field.
The outcome of a cell at a boundary may differ from the sweep's (another batch size).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results")
    ap.add_argument("cells", nargs="*", help="DIRECTION:IMPULSE (deg:N s), grid values")
    ap.add_argument("--save", default=None)
    ap.add_argument("--from", dest="t0", type=float, default=0.0)
    ap.add_argument("--to", dest="t1", type=float, default=np.inf)
    ap.add_argument("--every", type=float, default=0.02)
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")
    import re
    import sys
    argv = list(sys.argv[1:] if argv is None else argv)
    # (a negative direction such as -22.5:20 would read as an option)
    cell_args = [x for n, x in enumerate(argv) if (n == 0 or argv[n - 1] != "--set")
                 and (re.fullmatch(r"-?[0-9.]+:-?[0-9.]+", x)
                      or re.fullmatch(r"([\w.]+=-?[0-9.]+,?)+", x))]
    a = ap.parse_args([x for x in argv if x not in cell_args])
    a.cells = a.cells + cell_args
    if not a.cells:
        ap.error("give at least one DIRECTION:IMPULSE or AXIS=VALUE,... cell")
    import jax

    from capjax import results, sweep
    ds = results.load_results(a.results)
    raw = sweep.read_spec(ds.attrs["spec"])
    if a.set:
        raw = sweep.apply_overrides(raw, a.set)
    spec = sweep.load_spec(raw)
    grid = spec.grid()
    def named(c):
        if ":" in c:
            d, i = c.split(":")
            return {"direction": float(d), "impulse": float(i)}
        return {k: float(v) for k, v in (kv.split("=") for kv in c.strip(",").split(","))}

    named_cells = [named(c) for c in a.cells]
    cells = [tuple(nc.values()) for nc in named_cells]
    idx = []
    for nc in named_cells:
        k = [0] * len(grid.dims)
        for dim, v in nc.items():
            if dim not in grid.dims:
                raise SystemExit(f"{dim} is not an axis of this sweep: {list(grid.dims)}")
            coord = ds[dim].values
            j = int(np.argmin(np.abs(coord - v)))
            if abs(coord[j] - v) > 1e-6:
                raise SystemExit(f"{dim} = {v:g} is not a grid value: {list(coord)}")
            k[grid.dims.index(dim)] = j
        idx.append(int(np.ravel_multi_index(k, grid.shape)))
    params, push = grid.inputs(np.array(idx))
    cfg = spec.config
    f32 = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), t)  # noqa: E731
    with sweep._precision(cfg):
        pl = sweep.mjx_plant(cfg.robot, cfg.solver)
        fn = pl.rollout_fn(dataclasses.replace(cfg.mjx, record_trajectory=True))
        rec, traj = jax.jit(jax.vmap(fn, in_axes=(0, None, 0)))(f32(params), f32(spec.gait),
                                                                 f32(push))
        rec, traj = jax.device_get((rec, traj))
    tr = {k: np.asarray(v) for k, v in traj.items()}
    if a.save:
        np.savez(a.save, cells=np.array(cells), **tr,
                 **{"rec_" + k: np.asarray(getattr(rec, k)) for k in rec.__dataclass_fields__})
    t = tr["time"][0]
    every = max(1, int(round(a.every / float(t[1] - t[0]))))
    for j, nc in enumerate(named_cells):
        r = {k: float(np.asarray(getattr(rec, k))[j]) for k in
             ("fell", "t_fall", "detected", "slip", "touchdown_error", "am_request")}
        print("\n" + ", ".join(f"{k} {v:g}" for k, v in nc.items()) + ": "
              + ", ".join(f"{k} {v:.3g}" for k, v in r.items()))
        sp = tr["sole_pos"][j]
        v = np.gradient(sp[:, :, :2], axis=0) / np.gradient(t)[:, None, None]
        for n in range(0, len(t), every):
            if not a.t0 <= t[n] <= a.t1:
                continue
            print(f"t {t[n]:5.2f} sup {tr['support'][j, n]} landed {int(tr['landed'][j, n])} "
                  f"t_step {tr['t_step'][j, n]:4.2f} t_land {tr['t_land'][j, n]:4.2f} "
                  f"contact {tr['contact'][j, n].astype(int)} F {tr['sole_force'][j, n].round(0)} "
                  f"v_sole {np.linalg.norm(v[n], axis=-1).round(2)} swing_ref {tr['swing_ref'][j, n].round(3)} "
                  f"com_z {tr['com'][j, n, 2]:.3f} tilt {tr['root_tilt'][j, n].round(2)} "
                  f"am_level {tr['am_level'][j, n]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
