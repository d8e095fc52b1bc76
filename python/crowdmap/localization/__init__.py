"""Localization: a particle filter and its motion and measurement models.

- `motion`: the differential-drive odometry motion model (AMCL's, Probabilistic Robotics'
  sample_motion_model_odometry), vectorised over particles;
- `particle_filter`: `ParticleFilter`, augmented MCL with low-variance resampling, and
  `free_cell_sampler` for global initialisation and recovery;
- `flow_model`: the paper's flow-matching measurement model, calibrated and robust;
- `lidar_model`: the lidar likelihood field of a static occupancy grid (the AMCL baseline).
"""
