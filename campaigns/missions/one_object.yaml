# The base mission of the single-object campaigns: one bolt at a random place on the
# table (the trial's seed places it), sorted into its bin in the simulated cell. Campaign
# levels replace `scenario` (the object, its placement, the failure injected).
version: 1
name: one-object
description: One object picked and placed; the campaign says which and what goes wrong.
cell: ../../configs/pybullet_cell.yaml

scenario:
  random_bolts: {count: 1, placement: mixed}

bins:
  m4:    {position_m: [0.15, 0.45, 0.0],  categories: [M4x20]}
  m6:    {position_m: [0.40, 0.45, 0.0],  categories: [M6x30]}
  m8:    {position_m: [0.60, 0.42, 0.0],  categories: [M8x40]}
  m10:   {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  m12:   {position_m: [0.40, -0.45, 0.0], categories: [M12x60]}
  parts: {position_m: [0.62, -0.42, 0.0], categories: [cuboid]}

components:
  detector:
    name: depth_segmentation
    extra_templates: [{category: cuboid, long_m: 0.05, short_m: 0.03, height_m: 0.03}]
  pose:
    name: depth
    extra_templates: [{category: cuboid, long_m: 0.05, short_m: 0.03, height_m: 0.03}]

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 150, tick_s: 0.01}
