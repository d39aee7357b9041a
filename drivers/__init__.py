"""Robot drivers: the FRI protocol types and the robots that speak it (MuJoCo, obstacle arm)."""
