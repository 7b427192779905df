version: 1
cell: ../../configs/fake_cell.yaml
name: wrong-type
scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06]}
bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
limits: {tick_s: fast}
