# Sorting five bolts that touch each other and lie among parts the cell must leave alone, in
# the simulated cell (seed 001 §4.2's challenging scenes): bolts end to end and a bolt against
# a block, which depth alone sees as one region each, beside nuts, washers and blocks.
#
#   pickfsm run examples/bolt_sorting_cluttered.yaml
version: 1
name: bolt-sorting-cluttered
description: Five bolts, touching each other and the clutter around them, sorted into their bins.
cell: ../configs/pybullet_cell.yaml

scenario:
  bolts:
    # End to end along x: the M10's tip 2 mm from the M6's head.
    - {category: M10x50, position_m: [0.44, 0.09],  yaw_rad: 0.0}
    - {category: M6x30,  position_m: [0.495, 0.09], yaw_rad: 0.0}
    # Side by side at their heads, the shanks apart.
    - {category: M12x60, position_m: [0.57, -0.07], yaw_rad: 1.2}
    - {category: M8x40,  position_m: [0.47, -0.09], yaw_rad: -0.3}
    - {category: M4x20,  position_m: [0.52, 0.00],  yaw_rad: 0.8}
  clutter:
    - {shape: cuboid,   position_m: [0.535, 0.015], size_m: [0.016, 0.012, 0.008], yaw_rad: 0.8}
    - {shape: cylinder, position_m: [0.42, -0.02],  size_m: [0.022, 0.022, 0.004]}
    - {shape: cylinder, position_m: [0.60, 0.06],   size_m: [0.014, 0.014, 0.008]}
    - {shape: soft,     position_m: [0.53, -0.12],  size_m: [0.03, 0.02, 0.015]}

bins:
  m4:  {position_m: [0.15, 0.45, 0.0],  categories: [M4x20]}
  m6:  {position_m: [0.40, 0.45, 0.0],  categories: [M6x30]}
  m8:  {position_m: [0.60, 0.42, 0.0],  categories: [M8x40]}
  m10: {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  m12: {position_m: [0.40, -0.45, 0.0], categories: [M12x60]}

components:
  detector: {name: boltlite}
  pose: {name: box_depth}

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 300, tick_s: 0.01}
