"""tau = 0.

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli.core.jit``).
"""

from __future__ import annotations

from typing import NamedTuple

from fjm_cli.controllers.dispatch import register
from fjm_cli.core.jit import jit, jit_inline


class NoCtl(NamedTuple):
    """tau = 0."""

    unused: float = 0.0


@jit_inline
def none_control(c: NoCtl, z, xm, r, dz) -> float:
    return 0.0


@jit
def none_record(c: NoCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    pass


register(NoCtl, none_control, none_record, ())
