version: 1
cell: ../../configs/fake_cell.yaml
name: no-bin
scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06]}
    - {category: M10, position_m: [0.3, 0.1]}
bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
