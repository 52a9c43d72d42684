"""Active grasp learning (Kroemer et al. 2010): Continuum Gaussian Bandits and its benchmarks."""

from mpjax.grasping import bandits as bandits
from mpjax.grasping import cab1 as cab1
from mpjax.grasping import cgb as cgb
from mpjax.grasping import pose as pose
from mpjax.grasping import ucbc as ucbc
from mpjax.grasping import zooming as zooming

__all__ = ["bandits", "cab1", "cgb", "pose", "ucbc", "zooming"]
