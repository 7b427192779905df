# Sorting five bolts of five categories, standing and lying, into their bins, in the
# simulated cell (seed 001): depth-based detection and 3D pose recovery, selection by
# argmin J_i, the five-segment trajectory, and the three detection phases of seed 000
# watching every pick.
#
#   pickfsm run examples/bolt_sorting.yaml
version: 1
name: bolt-sorting
description: Five bolts, five categories, upright and horizontal, sorted into their bins.
cell: ../configs/pybullet_cell.yaml

scenario:
  bolts:
    - {category: M8x40,  position_m: [0.44, 0.08],  yaw_rad: 0.4}
    - {category: M12x60, position_m: [0.58, -0.08], yaw_rad: -0.9}
    - {category: M6x30,  position_m: [0.42, -0.11], upright: true}
    - {category: M10x50, position_m: [0.59, 0.11],  upright: true}
    - {category: M4x20,  position_m: [0.51, 0.00],  upright: true}

bins:
  m4:  {position_m: [0.15, 0.45, 0.0],  categories: [M4x20]}
  m6:  {position_m: [0.40, 0.45, 0.0],  categories: [M6x30]}
  m8:  {position_m: [0.60, 0.42, 0.0],  categories: [M8x40]}
  m10: {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  m12: {position_m: [0.40, -0.45, 0.0], categories: [M12x60]}

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 300, tick_s: 0.01}
