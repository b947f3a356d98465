"""Analysis of flexarm models: linear models about an operating point, their modes and frequency responses."""

from .linear import LinearizationError, LinearModel, Mode, linearize, natural_frequencies, operating_point

__all__ = ["linearize", "natural_frequencies", "LinearModel", "LinearizationError", "Mode", "operating_point"]
