version: 1
cell: ../../configs/fake_cell.yaml
name: unknown-failure
scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06]}
  failures:
    - {kind: explode, attempt: 1}
bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
