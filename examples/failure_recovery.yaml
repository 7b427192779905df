# The three failures of seed 000 §4.3 in the simulated cell, each injected
# physically, caught by its detection phase and recovered from:
#   phase 1 - the M8 bolt is pushed while the hand approaches   -> moved -> Relocate
#   phase 2 - the M10 bolt is shoved out by the closing fingers  -> no contact -> Relocate
#   phase 3 - the heavy cuboid slips at 4 N (it needs about 6 N)  -> contact lost -> 8 N, Relocate
# The summary lists which phase caught which failure.
#
#   pickfsm run examples/failure_recovery.yaml --summary summary.json
version: 1
name: failure-recovery
description: One failure per detection phase, detected and recovered, in the simulated cell.
cell: ../configs/pybullet_cell.yaml

scenario:
  bolts:
    - {category: M8x40,  position_m: [0.45, 0.09], yaw_rad: 0.3}
    - {category: M10x50, position_m: [0.58, -0.08], yaw_rad: -0.5}
  parts:
    - {shape: cuboid, category: cuboid, position_m: [0.50, -0.02], size_m: [0.05, 0.03, 0.03],
       mass_kg: 0.6, friction: 0.5}
  failures:
    - {kind: displace, category: M8x40, attempt: 1, after_s: 1.0, offset_m: [0.04, 0.0]}
    - {kind: squeeze_out, category: M10x50, attempt: 1}

components:
  detector:
    name: depth_segmentation
    extra_templates: [{category: cuboid, long_m: 0.05, short_m: 0.03, height_m: 0.03}]
  pose:
    name: depth
    extra_templates: [{category: cuboid, long_m: 0.05, short_m: 0.03, height_m: 0.03}]

bins:
  m8:    {position_m: [0.40, 0.45, 0.0],  categories: [M8x40]}
  m10:   {position_m: [0.15, -0.45, 0.0], categories: [M10x50]}
  parts: {position_m: [0.40, -0.45, 0.0], categories: [cuboid]}

retries: {relocate: 3, grasp: 3, pick: 3, reset: 3}
grasp: {initial_force_n: 4.0, force_step_n: 4.0, max_force_n: 12.0}
limits: {max_sim_time_s: 300, tick_s: 0.01}
