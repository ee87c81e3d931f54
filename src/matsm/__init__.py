"""matsm: Multi-Agent Temporal Segment Models (Krupnik, Mordatch, Tamar, CoRL 2019) in JAX."""

__version__ = "0.1.0"
