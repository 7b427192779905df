# A cell file (it has `backend:` and no `cell:`) with a bad value and a typo.
version: 1
name: bad-cell
backend: {name: fake}
gripper: {area_m2: -3.0e-4}
camera: {fx: 615.0, fy: 615.0, colour: rgb}
