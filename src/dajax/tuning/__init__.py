"""Objectives and tuning: the cost of a rollout, objectives of gains, certificates, and the
searches over gains (tune, sweeps, robust tuning, Pareto fronts)."""
