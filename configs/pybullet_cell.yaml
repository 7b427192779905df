# The simulated cell: a Franka Panda (pybullet_data URDF) with the proprioceptive
# soft gripper of seed 000 §3.3 on its hand, an eye-in-hand D435i-like RGB-D camera,
# a table (top at z = 0) and sorting bins. Headless.
version: 1
name: pybullet-cell
description: Panda + soft gripper + eye-in-hand RGB-D camera, in pybullet.
backend:
  name: pybullet
  gui: false
  physics_hz: 1000
robot:
  urdf: null                           # null: pybullet_data's franka_panda/panda.urdf
  tool_frame: panda_grasptarget
  camera_q: [0.0, -0.7348, 0.0, -2.4937, 0.0, 1.7589, 0.7853]   # survey pose: tool at (0.33, 0, 0.42)
camera:                                # D435i colour stream at 640x480
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 320.0
  cy: 240.0
  rate_hz: 10
  # On the hand, 65 mm behind the fingers, tilted 25° forward so the fingertips are in view.
  T_flange_cam:
    - [0.707107, -0.641352, 0.297771, -0.045962]
    - [0.707107, 0.641352, -0.297771, 0.045962]
    - [0.0, 0.421111, 0.907009, 0.02]
    - [0.0, 0.0, 0.0, 1.0]
gripper:                               # nominal model; the simulated one differs by the mismatch
  area_m2: 3.0e-4
  k_a_n_per_m: 800.0
  r_y_m_per_rad: 0.01
  r_x_m_per_rad: 0.04
  x_open_m: 0.04
  inertia_kg_m2: 1.6e-4                # finger mass 0.1 kg times r_x²
  p2_kpa: 20.0
  closed_x_f_m: 0.0008
components:
  detector: {name: depth_segmentation}
  pose: {name: depth}
  tracker: {name: partcf}            # seed 000 §3.2: part-based correlation filters
  # The momentum observer of seed 000 eq. 8; its damping was fitted on free motions
  # (`pickfsm calibrate contact configs/pybullet_cell.yaml --estimator momentum_observer`),
  # giving μ_max 0.29 N, so σ = 0.8 N keeps a 0.5 N margin. k = 10: this cell's slips and
  # drops of heavy or soft parts take 15-40 ms, which a 3-sample difference cannot see.
  contact: {name: momentum_observer, sigma_n: 0.8, delta_n: 0.75, k: 10, damping_n_s_per_m: 1.97}
  fusion: {name: paper}
  selector: {name: optimization}
  planner: {name: placo}
