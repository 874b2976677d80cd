"""Simulated worlds (registered as sim-*); filled in by the simulator work."""
