"""Movement primitives: DMPs, motion templates, splines, tracking controllers."""

from mpjax.primitives import motion_templates  # noqa: F401
from mpjax.primitives import splines as splines
from mpjax.primitives import tracking as tracking
