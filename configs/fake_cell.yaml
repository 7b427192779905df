# A fake cell: a Cartesian gantry (joints x, y, z, yaw), a downward camera on the
# tool, and the proprioceptive soft gripper of seed 000 §3.3. No simulator.
version: 1
name: fake-cell
description: Scripted cell for unit tests and examples.
backend:
  name: fake
  proprio_rate_hz: 1000
robot:
  camera_q: [0.45, 0.0, 0.40, 0.0]      # survey pose: tool 0.40 m above the table
camera:
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 320.0
  cy: 240.0
  rate_hz: 30
  # Camera 0.12 m above the tool tip, 0.03 m to the side (tool frame: z points down).
  T_flange_cam:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, 1.0, 0.0, 0.03]
    - [0.0, 0.0, 1.0, -0.12]
    - [0.0, 0.0, 0.0, 1.0]
gripper:                                # nominal model (the estimator uses these)
  area_m2: 3.0e-4
  k_a_n_per_m: 800.0
  r_y_m_per_rad: 0.01
  r_x_m_per_rad: 0.04
  x_open_m: 0.04
  inertia_kg_m2: 1.0e-4
  p2_kpa: 20.0
  closed_x_f_m: 0.0008
components:                             # defaults; a mission may override any of them
  detector: {name: fake}
  pose: {name: table_plane, grasp_height_m: 0.006}
  tracker: {name: fake}
  contact: {name: quasistatic, sigma_n: 0.8, delta_n: 0.75, k: 3}
  fusion: {name: paper, alpha: -1.0, beta: -0.002, blend: 0.5, mu0: 0.5}
  selector: {name: optimization}
  planner: {name: gantry}
