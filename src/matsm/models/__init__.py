"""Temporal Segment Models, the conditional two-agent model, and their training."""

from matsm.models.kinds import ConditionalTSM, SingleStepModel, TSMModel
from matsm.models.tsm import TSM, TSMConfig

__all__ = ["TSM", "ConditionalTSM", "SingleStepModel", "TSMConfig", "TSMModel"]
