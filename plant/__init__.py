"""plant: the nonlinear electrohydraulic cylinder model of the paper (eq. 1-9, 30), in numba."""

from plant.model import AXIS_FIELDS, Plant, axis_params, equilibrium

__all__ = ["AXIS_FIELDS", "Plant", "axis_params", "equilibrium"]
