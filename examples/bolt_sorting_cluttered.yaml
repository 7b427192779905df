# Sorting bolts that touch, among clutter the cell must leave alone (seed 001 §4.1's challenging
# conditions in the cell): the learned detector (YOLOv8n-BoltLite, shipped weights) finds each bolt,
# and the box_depth pose estimator segments it inside its own box, where a depth-only segmentation
# sees two touching bolts as one object.
#
#   pickfsm run examples/bolt_sorting_cluttered.yaml
#   pickfsm run examples/bolt_sorting_cluttered.yaml --set components.detector.name=depth_segmentation \
#       --set components.pose.name=depth        # the depth-only baseline, for comparison
version: 1
name: bolt-sorting-cluttered
description: Touching bolts among nuts, washers and a block, sorted into their bins.
cell: ../configs/pybullet_cell.yaml

components:
  detector: {name: boltlite}
  pose: {name: box_depth}

scenario:
  bolts:
    # Two lying bolts side by side, 2 mm apart.
    - {category: M8x40,  position_m: [0.45, 0.060], yaw_rad: 0.0}
    - {category: M6x30,  position_m: [0.45, 0.0735], yaw_rad: 0.0}
    # A lying bolt touching an upright one.
    - {category: M12x60, position_m: [0.56, -0.06], yaw_rad: 1.2}
    - {category: M10x50, position_m: [0.575, -0.066], upright: true}
    - {category: M4x20,  position_m: [0.50, -0.10], yaw_rad: -0.5}
  clutter:
    - {shape: cylinder, size_m: [0.016, 0.016, 0.007], position_m: [0.52, 0.04], mass_kg: 0.01}
    - {shape: cylinder, size_m: [0.020, 0.020, 0.003], position_m: [0.43, -0.04], mass_kg: 0.01}
    - {shape: cuboid,   size_m: [0.03, 0.02, 0.015],   position_m: [0.60, 0.10], mass_kg: 0.05}

bins:
  m4:  {position_m: [0.15, 0.45, 0.0],  categories: [M4x20]}
  m6:  {position_m: [0.40, 0.45, 0.0],  categories: [M6x30]}
  m8:  {position_m: [0.60, 0.42, 0.0],  categories: [M8x40]}
  m10: {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  m12: {position_m: [0.40, -0.45, 0.0], categories: [M12x60]}

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 400, tick_s: 0.01}
