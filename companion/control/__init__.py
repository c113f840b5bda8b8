"""SDRE landing control (SPEC §3): error state, weights, Riccati gains, attitude mapping."""
