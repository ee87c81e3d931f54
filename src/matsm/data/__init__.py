"""Exploration data: collected with an env's exploration policy (``matsm.envs.exploration``), datasets on disk,
segment windows."""

from matsm.data.collect import collect, collect_host, policy_of, rollout
from matsm.data.dataset import Dataset, DatasetError, load, save
from matsm.data.segments import Segments

__all__ = ["Dataset", "DatasetError", "Segments", "collect", "collect_host", "load", "policy_of", "rollout", "save"]
