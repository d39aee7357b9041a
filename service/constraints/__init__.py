"""Unilateral constraints: fixed-size rows (J_c, c, ċ, c̈_min, c̈_max), inactive rows at ±inf."""

from service.constraints.base import Constraint, ConstraintRows

__all__ = ["Constraint", "ConstraintRows"]
