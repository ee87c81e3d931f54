"""Baselines: the single-step MLP model (MADDPG comes later)."""
