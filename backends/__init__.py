"""Backends: one object per device of a cell, behind pickfsm.protocols (fake, pybullet, replay)."""
