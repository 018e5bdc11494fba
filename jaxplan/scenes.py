"""Scene constructors and I/O in one namespace: ``jp.scenes.orchard(...)``, ``jp.scenes.load(path)``, ..."""

from .mjcf import from_mjcf as from_mjcf
from .mjcf import to_mjcf as to_mjcf
from .scene import from_primitives as from_primitives
from .scene import load as load
from .scene import load_meta as load_meta
from .scene import pad as pad
from .scene import save as save
from .scene import stack as stack
from .mbm import iter_mbm as iter_mbm
from .mbm import load_mbm as load_mbm
from .orchard import measure_obstacle_ratio as measure_obstacle_ratio
from .orchard import orchard as orchard
from .tabletop import tabletop as tabletop
from .tabletop import tabletop_set as tabletop_set
