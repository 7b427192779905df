"""Proprioception of the soft gripper: its model, the fingertip force, contact and contact loss."""
