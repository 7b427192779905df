# The base mission of seed 001 Table 6: a scene of random bolts (the campaign sets how
# many; the trial's seed places them), three of them picked one after the other by the
# target-selection strategy under test.
version: 1
name: multi-bolt
description: Three picks from a scene of 3-6 random bolts.
cell: ../../configs/pybullet_cell.yaml

scenario:
  random_bolts: {count: 4, placement: mixed}

bins:
  m4:  {position_m: [0.15, 0.45, 0.0],  categories: [M4x20]}
  m6:  {position_m: [0.40, 0.45, 0.0],  categories: [M6x30]}
  m8:  {position_m: [0.60, 0.42, 0.0],  categories: [M8x40]}
  m10: {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  m12: {position_m: [0.40, -0.45, 0.0], categories: [M12x60]}

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 240, tick_s: 0.01, max_objects: 3}
