"""jaxplan: batched, differentiable obstacle-avoiding motion planning for fruit-picking arms in JAX."""

from . import arms as arms
from . import geometry as geometry
from . import kinematics as kinematics
from . import mbm as mbm
from . import urdf as urdf
from . import potentials as potentials
from . import scene as scene
from . import scenes as scenes
from .errors import (
    CollisionError as CollisionError,
    ConfigError as ConfigError,
    InputError as InputError,
    JaxplanError as JaxplanError,
    RobotModelError as RobotModelError,
    SceneError as SceneError,
    UnreachableError as UnreachableError,
)
from .geometry import clearance as clearance
from .geometry import is_free as is_free
from .geometry import link_clearance as link_clearance
from .kinematics import Arm as Arm
from .kinematics import fk as fk
from .kinematics import from_dh as from_dh
from .kinematics import joint_positions as joint_positions
from .kinematics import tool_pose as tool_pose
from .potentials import APFParams as APFParams
from .potentials import potential as potential
from .scene import Scene as Scene

__version__ = "0.1.0"
