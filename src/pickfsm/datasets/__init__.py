"""Data sets rendered in the simulated cell (`pickfsm dataset ...`).

These are workflows, not components: they run missions in the pybullet cell and
write what its camera saw with the ground truth, so they sit above the states
and the mission, beside the CLI. `tracking`: eye-in-hand occlusion sequences in
the OTB layout; `bolts`: bolt detection images in the YOLO layout, with depth and the
robot state of each image.
"""
