# BoltLite without WD-IOU (seed 001 Table 3's removal ablation).
nc: 5
e_c2f: true
lca: true
sa_pan: true
wd_iou: false
