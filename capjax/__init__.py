"""capjax: differentiable, batched capturability-based biped balance control.

A JAX implementation of Kojio et al., "Unified Balance Control for Biped Robots Including
Modification of Footsteps with Angular Momentum and Falling Detection Based on
Capturability" (IROS 2019), for push-recovery parameter studies.
"""

from capjax import falling, footguided, gait, lipm, momentum, stepping
from capjax.controller import Command, Observation, controller_step
from capjax.errors import CapjaxError, ConfigError, RobotModelError
from capjax.gait import GaitState
from capjax.lipm import capture_point, omega
from capjax.params import ControllerParams, GaitParams, Push, SoleGeometry, Strategies, StrideLimits
from capjax.plants.lipm import LipmConfig, Record, batch_axes, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "CapjaxError", "Command", "ConfigError", "ControllerParams", "GaitParams", "GaitState",
    "LipmConfig", "Observation", "Push", "Record", "RobotModelError", "SoleGeometry",
    "Strategies", "StrideLimits", "batch_axes", "capture_point", "controller_step",
    "falling", "footguided", "gait", "lipm", "momentum", "omega", "simulate",
    "simulate_batch", "stepping",
]
