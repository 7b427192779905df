"""Hand-eye calibration (seed 001 §3.2.1)."""
