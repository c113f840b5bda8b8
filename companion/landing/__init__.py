"""The per-UAV landing automaton (paper Fig. 5a)."""
