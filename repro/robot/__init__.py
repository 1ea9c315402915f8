"""The robot as data, below both the simulation and the rewards: its state (named arrays, no simulator), its joint
table and motor model, and the clamp's share of torque. Numpy only."""
