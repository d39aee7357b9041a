"""Collision geometry and distance computation (python-fcl) for the cell."""
