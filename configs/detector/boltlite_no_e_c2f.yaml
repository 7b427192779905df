# BoltLite without E-C2F (seed 001 Table 3's removal ablation).
nc: 5
e_c2f: false
lca: true
sa_pan: true
wd_iou: true
