"""jaxplan: batched, differentiable obstacle-avoiding motion planning for fruit-picking arms in JAX.

The method of "Obstacle Avoidance Path Planning for Apple Picking Robotic Arm Incorporating
Artificial Potential Field and A* Algorithm": D-H kinematics (:func:`fk`), an artificial potential field
(:func:`potential`, eq. 6–12) stepping through joint space, a local-minimum test and an A* escape
to a temporary target, the improved RRT-APF re-planner, and a 4th-degree B-spline smoother; every
path re-checked densely, and checked by MuJoCo on request (:func:`validate`).

Main entry points:
  plan, plan_batch     one problem, or B problems in one call (:class:`PlannerConfig`, :class:`PlanResult`)
  sweep, monte_carlo   gain sweeps and Monte-Carlo runs over many problems, resumable row logs
  potential, APFParams the field of eq. 12, differentiable (``jax.grad``) in q and in the gains
  fk, clearance, is_free, ik   kinematics, distances, collision and pick-pose IK, all broadcasting
  fused.is_free        the same collision test as one GPU kernel, for large flat batches
  validate             an independent MuJoCo (native or MJX) check of planned paths
  arms, scenes, problems       the UR5 and URDF arms; orchard, table-top and MotionBenchMaker scenes

Example:
  >>> import jax, jaxplan as jp
  >>> arm = jp.problems.orchard_arm()
  >>> scene, info = jp.scenes.orchard(seed=0, obstacle_ratio=0.25, return_info=True)
  >>> probs = jp.problems.orchard_problems(arm, scene, 64, key=jax.random.PRNGKey(0), approach=-info["approach"])
  >>> res = jp.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=jax.random.PRNGKey(1))
  >>> jp.validate(arm, scene, res, backend="native").all()

Errors on bad input are :class:`JaxplanError` subclasses naming the value and what is allowed.
The command line: ``jaxplan demo | plan | mbm | bench | sweep | mc`` (``jaxplan --help``).
"""

import os as _os

# jaxlib 0.10's CPU backend miscompiles some large broadcast-multiply-sum patterns in its YNNPACK
# fusion (silently wrong values). Turn that fusion off unless the user set it; XLA reads the flag
# when the CPU backend starts, which is after this import in any normal program.
if "xla_cpu_experimental_ynn_fusion_type" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " --xla_cpu_experimental_ynn_fusion_type=").strip()

from . import apf as apf
from . import arms as arms
from . import astar as astar
from . import batch as batch
from . import compiling as compiling
from . import fused as fused
from . import geometry as geometry
from . import kinematics as kinematics
from . import mbm as mbm
from . import memory as memory
from . import records as records
from . import urdf as urdf
from . import orchard as orchard
from . import potentials as potentials
from . import problems as problems
from . import rrt as rrt
from . import smoothing as smoothing
from . import tuning as tuning
from .validate import first_contact as first_contact
from .validate import validate as validate
from . import scene as scene
from . import scenes as scenes
from .errors import (
    BatchTooLargeError as BatchTooLargeError,
    CollisionError as CollisionError,
    ConfigError as ConfigError,
    InputError as InputError,
    JaxplanError as JaxplanError,
    RobotModelError as RobotModelError,
    SceneError as SceneError,
    UnreachableError as UnreachableError,
)
from .batch import PlannerConfig as PlannerConfig
from .batch import plan as plan
from .batch import plan_batch as plan_batch
from . import sharding as sharding
from .montecarlo import monte_carlo as monte_carlo
from .sweep import sweep as sweep  # the function; the module is jaxplan.sweep in sys.modules (from jaxplan.sweep import ...)
from .geometry import clearance as clearance
from .ik import ik as ik
from .geometry import is_free as is_free
from .geometry import link_clearance as link_clearance
from .kinematics import Arm as Arm
from .kinematics import fk as fk
from .kinematics import from_dh as from_dh
from .kinematics import joint_positions as joint_positions
from .kinematics import tool_pose as tool_pose
from .potentials import APFParams as APFParams
from .potentials import potential as potential
from .refine import RefineConfig as RefineConfig
from .refine import RefineParams as RefineParams
from .refine import refine as refine
from .scene import Scene as Scene
from .types import Path as Path
from .types import PlanResult as PlanResult
from .types import Status as Status

__version__ = "0.1.0"
