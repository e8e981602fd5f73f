"""Whole-body kinematics on MJX and Levenberg-Marquardt IK (Sugihara's damping).

``kinematics``: forward kinematics, COM, sole poses, centroidal angular momentum and its
matrix ``A_G(q)``, ``integrate``/``difference`` on the floating-base configuration space.
``ik``: :func:`ik_step`, one control tick of LM IK with sole, COM, root-rotation,
angular-momentum and posture tasks, joint limits and the root tilt limit.
``stabilizer``: ankle damping control and foot force difference control (the ZMP on the
real contacts).
"""

from capjax.wholebody.ik import (
    IKConstants,
    IKInfo,
    IKTargets,
    IKWeights,
    default_weights,
    ik_constants,
    ik_step,
    limit_tilt_quat,
    limit_tilt_rot,
    targets_at,
)
from capjax.wholebody.stabilizer import ankle_damping_step, force_difference_step, left_share, sole_tilt
from capjax.wholebody.kinematics import (
    centroidal_angular_momentum,
    centroidal_momentum_matrix,
    com,
    difference,
    forward_kinematics,
    integrate,
    root_rotation,
    site_pose,
)

__all__ = [
    "IKConstants",
    "IKInfo",
    "IKTargets",
    "IKWeights",
    "ankle_damping_step",
    "centroidal_angular_momentum",
    "centroidal_momentum_matrix",
    "com",
    "default_weights",
    "difference",
    "force_difference_step",
    "forward_kinematics",
    "ik_constants",
    "ik_step",
    "integrate",
    "left_share",
    "limit_tilt_quat",
    "limit_tilt_rot",
    "root_rotation",
    "site_pose",
    "sole_tilt",
    "targets_at",
]
