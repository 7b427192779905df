# BoltLite without SA-PAN (seed 001 Table 3's removal ablation).
nc: 5
e_c2f: true
lca: true
sa_pan: false
wd_iou: true
