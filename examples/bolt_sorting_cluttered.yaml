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
    # Each of these three touches a part at one end (1 mm apart): depth alone sees one region,
    # too long for any bolt.
    - {category: M6x30,  position_m: [0.44, 0.09],   yaw_rad: 0.0}
    - {category: M12x60, position_m: [0.57, -0.07],  yaw_rad: 1.2}
    - {category: M8x40,  position_m: [0.47, -0.09],  yaw_rad: -0.3}
    # These two lie apart.
    - {category: M10x50, position_m: [0.53, 0.03],   upright: true}
    - {category: M4x20,  position_m: [0.42, -0.01],  yaw_rad: 0.5}
  clutter:
    - {shape: cylinder, position_m: [0.482, 0.09],   size_m: [0.022, 0.022, 0.004]}
    - {shape: cuboid,   position_m: [0.564, -0.0854], size_m: [0.016, 0.012, 0.008], yaw_rad: 1.2}
    - {shape: soft,     position_m: [0.5235, -0.1065], size_m: [0.03, 0.02, 0.015], yaw_rad: -0.3}
    - {shape: cylinder, position_m: [0.60, 0.06],    size_m: [0.014, 0.014, 0.008]}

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
