# YOLOv8n-BoltLite (seed 001 §3.1): YOLOv8n-style with the four changes on.
# `pickfsm train detector --config` reads it; every key is a field of pickfsm.detection.model.ModelConfig.
nc: 5
e_c2f: true
lca: true
sa_pan: true
wd_iou: true
wd_iou_mu: 1.0
