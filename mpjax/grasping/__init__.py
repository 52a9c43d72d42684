"""Active grasp learning (Kroemer et al. 2010): Continuum Gaussian Bandits and its benchmarks."""

from mpjax.grasping import cgb as cgb
