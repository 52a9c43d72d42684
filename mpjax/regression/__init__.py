"""Regression: locally weighted regression, Gaussian processes and their kernels."""

from mpjax.regression import gp as gp
from mpjax.regression import kernels as kernels
from mpjax.regression import lwr as lwr

__all__ = ["gp", "kernels", "lwr"]
