"""Kinematics and motion planning: Pinocchio/placo IK, the five-segment trajectory, feasibility."""
