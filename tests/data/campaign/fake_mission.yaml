# The mission of the campaign tests: two objects in the fake cell (about 0.3 s a run).
version: 1
name: fake-campaign-mission
cell: ../../../configs/fake_cell.yaml
scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06], size_m: [0.040, 0.012, 0.012]}
    - {category: M8, position_m: [0.52, -0.05], yaw_rad: 0.6, size_m: [0.050, 0.016, 0.016]}
bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
  large_bolts: {position_m: [0.15, -0.42, 0.0], categories: [M8]}
limits: {max_sim_time_s: 200, tick_s: 0.01}
