"""Movement primitives: DMPs, motion templates and their SMDP executor, splines, tracking controllers."""

from mpjax.primitives import dmp as dmp
from mpjax.primitives import motion_templates as motion_templates
from mpjax.primitives import smdp as smdp
from mpjax.primitives import splines as splines
from mpjax.primitives import tracking as tracking

__all__ = ["dmp", "motion_templates", "smdp", "splines", "tracking"]
