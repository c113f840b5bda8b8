"""Target estimation: where the pad is relative to the UAV, and how the rover moves."""
