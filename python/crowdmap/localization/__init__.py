"""Localization: a particle filter, its motion and measurement models, and one way to run
them.

- `localizer`: the `Localizer` protocol on plain arrays (odometry increment, lidar scan,
  robot-frame crowd movements, tracked people), `FilterConfig`, `Fusion` and
  `make_localizer`, which builds ``odometry``, ``amcl``, ``crowd`` or ``fused`` by name;
- `motion`: the differential-drive odometry motion model (AMCL's, Probabilistic Robotics'
  sample_motion_model_odometry), vectorised over particles;
- `particle_filter`: `ParticleFilter`, augmented MCL with low-variance resampling, and
  `free_cell_sampler` for global initialisation and recovery;
- `flow_model`: the flow measurement model: the mixture likelihood of flow map format 2
  (default), the calibrated angle score and the paper's literal q;
- `lidar_model`: the lidar likelihood field of a static occupancy grid (the AMCL
  baseline), leaving out beams that end on tracked people, with beam skipping.
"""

from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.localizer import (
    METHODS,
    DeadReckoning,
    FilterConfig,
    Fusion,
    Localizer,
    ParticleLocalizer,
    make_localizer,
    odometry_increment,
)
from crowdmap.localization.particle_filter import Estimate, ParticleFilter

__all__ = [
    "METHODS",
    "DeadReckoning",
    "Estimate",
    "FilterConfig",
    "FlowMatchingModel",
    "Fusion",
    "LikelihoodFieldModel",
    "Localizer",
    "ParticleFilter",
    "ParticleLocalizer",
    "make_localizer",
    "odometry_increment",
]
