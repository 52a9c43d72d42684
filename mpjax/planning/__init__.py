"""Planners: AICO (approximate inference control), planning movement primitives (PMP) and the
Ch. 8 DMP baseline that PMP is compared with."""

from mpjax.planning import aico as aico
from mpjax.planning import dmp_baseline as dmp_baseline
from mpjax.planning import pmp as pmp

__all__ = ["aico", "dmp_baseline", "pmp"]
