"""Latent-space trajectory optimization (the paper's Algorithm 1)."""

from matsm.planning.latent import Plan, PlannerConfig, aggregate, plan, plan_joint

__all__ = ["Plan", "PlannerConfig", "aggregate", "plan", "plan_joint"]
