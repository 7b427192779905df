# Seed 001 Table 5: grasp success and task execution time under controlled conditions,
# one bolt a trial, per category, placement and end-effector, 50 trials each.
#
# End-effectors: the paper has a parallel gripper and a five-finger hand; the cell has the
# proprioceptive soft gripper of seed 000 and a rigid parallel gripper (the Panda's own
# fingers under position control with a force limit, finger position only), which stands
# beside the paper's parallel gripper. 5 x 2 x 2 x 50 = 1000 trials, as in the paper.
#
# The paper's pipeline: the learned detector (YOLOv8n-BoltLite, seed 001 §3.1) and its box
# turned into a grasp (§3.2). Segments timed by ruckig on the paper's paths (the quintic's
# 12.4 s task time here is that of an arm planned at 0.3 of the Panda's limits); the camera at
# 15 Hz, a D435 rate, since at the cell's 10 Hz the faster approach leaves the phase 1 tracker
# 20-30 px a frame to follow and it loses small bolts (false 'moved' alarms).
#
#   pickfsm campaign run campaigns/seed001_table5.yaml --out runs/table5 --workers 2
#   pickfsm campaign report runs/table5
version: 1
name: seed001-table5
description: Controlled single-bolt grasps per category, placement and end-effector (seed 001 Table 5).
mission: missions/one_object.yaml
seed: 0
trials: 50
timeout_s: 900
report: seed001_table5
set:
  components.detector: {name: boltlite}
  components.pose: {name: box_depth}
  components.planner.profile: ruckig
  cell.camera.rate_hz: 15
factors:
  gripper:
    levels:
      soft: {}
      rigid: {cell.backend.gripper: rigid, components.contact: {name: finger_position}}
  placement:
    key: scenario.random_bolts.placement
    levels: [upright, horizontal]
  category:
    levels:
      M4x20:  {scenario.random_bolts.categories: [M4x20]}
      M6x30:  {scenario.random_bolts.categories: [M6x30]}
      M8x40:  {scenario.random_bolts.categories: [M8x40]}
      M10x50: {scenario.random_bolts.categories: [M10x50]}
      M12x60: {scenario.random_bolts.categories: [M12x60]}
quick: {trials: 1}
