"""Exploration data: the paper's semi-random policy, datasets on disk, segment windows."""

from matsm.data.collect import collect, collect_host, rollout
from matsm.data.dataset import Dataset, DatasetError, load, save
from matsm.data.exploration import ExplorationPolicy
from matsm.data.segments import Segments

__all__ = ["Dataset", "DatasetError", "ExplorationPolicy", "Segments", "collect", "collect_host", "load",
           "rollout", "save"]
