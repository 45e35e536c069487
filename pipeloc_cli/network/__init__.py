"""The pipe network map: the hybrid metric-topological map of paper II-D, II-E."""

from .model import HybridMap

__all__ = ["HybridMap"]
