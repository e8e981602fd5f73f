"""Which joints can store the angular momentum the controller asks for?

For each robot, the centroidal angular momentum one joint makes per rad/s (the column of
the centroidal momentum matrix A_G at the nominal posture, root at rest; C MuJoCo's
``subtree_angmom`` of the root body) and what it can store over its range: the integral of
L over time that a joint sweeping from its nominal angle to a limit gives, |A_G,j| x
(limit - nominal), in N m s^2 (the momentum-equivalent posture of the point mass, theta x
I_G, is the same integral). The point mass's budget is I_G x theta_lim.

    python studies/momentum_capacity.py [--robot jaxon chidori] [--axis y]

``--arms``: both shoulders' pitch momentum per rad/s (swung together) against their
elevation, the other joints nominal.

Measured (2026-12-20): at JAXON's nominal posture one shoulder pitch makes 0.12 N m s of
pitch momentum per rad/s (the arm hangs: the orbital and spin parts of its momentum about
the robot's COM nearly cancel) against 7.8 for the waist pitch; swung together from there
the arms store 0.7 N m s^2 against the point mass's budget of 7.2 (24 kg m^2 x 0.3 rad).
Raised, they count: both arms make 0.24 N m s per rad/s hanging, 0.84 at -1 rad, 1.96
horizontal (-1.57), 3.5 at -2.5 (overhead). An IK that linearises at the hanging pose
(minimum-norm steps) therefore puts the momentum into the waist; arms that "mainly swing"
as the paper's JAXON's do would have to be swung up through large arcs.
"""

from __future__ import annotations

import argparse

import numpy as np


def _angmom(m, d, root: int, qpos, dofs) -> np.ndarray:
    """(3,) centroidal angular momentum (N m s) at ``qpos`` with unit velocity on ``dofs``
    (the rest at rest): C MuJoCo's ``subtree_angmom`` of the root body."""
    import mujoco
    d.qpos[:] = qpos
    d.qvel[:] = 0.0
    d.qvel[list(dofs)] = 1.0
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    return np.array(d.subtree_angmom[root])


def capacity(robot_name: str, axis: int = 1):
    """``[(joint, L per rad/s (3,), capacity to the lower / upper limit (N m s^2))]``
    and the whole body's centroidal inertia about ``axis`` (kg m^2)."""
    import mujoco

    from capjax import robots
    r = robots.load_robot(robot_name)
    m = r.mj_model
    d = mujoco.MjData(m)
    root = int(r.body_id[r.root_body])
    rows = []
    for j in range(m.njnt):
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        a = _angmom(m, d, root, r.qpos0, [m.jnt_dofadr[j]])
        q0 = float(r.qpos0[m.jnt_qposadr[j]])
        lo, hi = (float(x) for x in m.jnt_range[j])
        rows.append((mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j), a,
                     abs(a[axis]) * (q0 - lo), abs(a[axis]) * (hi - q0)))
    # (the free root's angular velocity: the rigid whole body)
    inertia = float(_angmom(m, d, root, r.qpos0, [3 + axis])[axis])
    return rows, inertia, float(r.theta_lim)


def arm_elevation(robot_name: str = "jaxon",
                  angles=(0.5, 0.0, -0.5, -1.0, -1.57, -2.0, -2.5, -3.0)):
    """``[(shoulder pitch, L_y per rad/s of both shoulder pitches swung together)]``."""
    import mujoco

    from capjax import robots
    r = robots.load_robot(robot_name)
    m = r.mj_model
    d = mujoco.MjData(m)
    root = int(r.body_id[r.root_body])
    js = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_shoulder_pitch") for s in "lr"]
    out = []
    for ang in angles:
        q = np.array(r.qpos0)
        q[[m.jnt_qposadr[j] for j in js]] = ang
        out.append((float(ang), float(_angmom(m, d, root, q, [m.jnt_dofadr[j] for j in js])[1])))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", nargs="+", default=["jaxon", "chidori"])
    ap.add_argument("--axis", choices=["x", "y"], default="y",
                    help="y: pitch (forward / backward pushes), x: roll")
    ap.add_argument("--arms", action="store_true",
                    help="both shoulders' pitch momentum against their elevation (jaxon)")
    a = ap.parse_args(argv)
    k = "xyz".index(a.axis)
    if a.arms:
        for ang, v in arm_elevation("jaxon"):
            print(f"  shoulder pitch {ang:+5.2f} rad: L_y {v:+.3f} N m s per rad/s of both arms")
        return
    for name in a.robot:
        rows, inertia, theta_lim = capacity(name, k)
        print(f"{name}: whole-body I_G about {a.axis} {inertia:.1f} kg m^2; point-mass budget "
              f"I_G x theta_lim = {inertia * theta_lim:.2f} N m s^2 (theta_lim {theta_lim:g})")
        print(f"  {'joint':18s} {'L_' + a.axis + ' per rad/s':>14s}  capacity to lower / upper "
              f"limit (N m s^2)")
        for j, v, lo, hi in sorted(rows, key=lambda r: -abs(r[1][k])):
            if abs(v[k]) >= 1e-3:
                print(f"  {j:18s} {v[k]:+14.3f}  {lo:6.2f} / {hi:6.2f}")


if __name__ == "__main__":
    main()
