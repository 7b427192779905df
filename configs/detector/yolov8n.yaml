# The plain YOLOv8n-style network (width 0.25, depth 0.33): every BoltLite change off.
nc: 5
e_c2f: false
lca: false
sa_pan: false
wd_iou: false
