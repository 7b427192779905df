# BoltLite without LCA (seed 001 Table 3's removal ablation).
nc: 5
e_c2f: true
lca: false
sa_pan: true
wd_iou: true
