"""Policy search: CMA-ES and the thesis' episode- and step-based methods behind one ask/tell base
(:mod:`mpjax.search.base`), with pycma's stopping rules (:mod:`mpjax.search.stopping`)."""

from mpjax.search import base as base
from mpjax.search import cem as cem
from mpjax.search import cmaes as cmaes
from mpjax.search import enac as enac
from mpjax.search import finite_difference as finite_difference
from mpjax.search import pgpe as pgpe
from mpjax.search import pi2 as pi2
from mpjax.search import power as power
from mpjax.search import reinforce as reinforce
from mpjax.search import rwr as rwr
from mpjax.search import step_based as step_based
from mpjax.search import stopping as stopping
from mpjax.search.base import METHODS as METHODS
from mpjax.search.base import make_bounds as make_bounds
from mpjax.search.base import minimize as minimize
from mpjax.search.base import run as run
from mpjax.search.base import run_to_target as run_to_target
from mpjax.search.stopping import Stopping as Stopping
