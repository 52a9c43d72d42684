"""Value-based batch reinforcement learning: fitted Q-iteration (:mod:`.fqi`), LAWER (:mod:`.lawer`,
its kernel storages :mod:`.lawer_kernels`), the cross-entropy FQI baselines of thesis Ch. 4
(:mod:`.ce_fqi`) and the online collect–fit–evaluate loop (:mod:`.online`)."""

from mpjax.value import ce_fqi as ce_fqi
from mpjax.value import fqi as fqi
from mpjax.value import lawer as lawer
from mpjax.value import lawer_kernels as lawer_kernels
from mpjax.value import online as online

__all__ = ["ce_fqi", "fqi", "lawer", "lawer_kernels", "online"]
