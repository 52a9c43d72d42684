"""Policy search: CMA-ES and the thesis' episode- and step-based methods behind one ask/tell protocol."""

from mpjax.search import base as base
from mpjax.search.base import METHODS as METHODS
from mpjax.search.base import make_bounds as make_bounds
from mpjax.search.base import minimize as minimize
from mpjax.search.base import run as run
