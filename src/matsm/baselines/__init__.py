"""Baselines: MADDPG (``maddpg``: the algorithm, its actors as policies; ``maddpg_run``: its run
folders, replay data and exact resume). The single-step model is a model kind,
``matsm.models.single_step``."""
