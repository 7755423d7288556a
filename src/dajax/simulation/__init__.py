"""Simulation: rollouts of the closed loop (continuous or sampled-data), what they keep, and
what is read off them."""
