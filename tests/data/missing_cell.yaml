version: 1
name: missing-cell
cell: no_such_cell.yaml
scenario:
  objects:
    - {category: M6, position_m: [0.40, 0.06]}
bins:
  small_bolts: {position_m: [0.15, 0.42, 0.0], categories: [M6]}
