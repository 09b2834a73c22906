"""Every GTSAM key symbol blockgraph uses, in one place.

=======  ==========================================  ================
symbol   variable                                    GTSAM type
=======  ==========================================  ================
``b``    bias group ``g`` (theta, px)                 Vector (p)
``p``    ground point ``j`` (local ENU, m)            Point3
=======  ==========================================  ================

Pushbroom parameter blocks (issue 4) and UAV poses (issue 6) add their symbols here.
"""

from __future__ import annotations

import gtsam

__all__ = [
    "BIAS",
    "POINT",
    "bias_key",
    "point_key",
    "describe_key",
    "is_indeterminate",
    "indeterminate_symbol",
]

BIAS = "b"
POINT = "p"


def bias_key(g: int) -> int:
    """Key of bias group ``g``."""
    return int(gtsam.symbol(BIAS, int(g)))


def point_key(j: int) -> int:
    """Key of ground point ``j``."""
    return int(gtsam.symbol(POINT, int(j)))


def describe_key(key: int) -> str:
    """``"b3"`` / ``"p17"`` for a key (GTSAM's own formatting)."""
    s = gtsam.Symbol(key)
    return f"{chr(s.chr())}{s.index()}"


def is_indeterminate(exc: BaseException) -> bool:
    """Whether ``exc`` is GTSAM's indeterminate-system exception (a singular linear system)."""
    text = str(exc)
    return "ndeterminant" in text or "ndeterminate" in text


def indeterminate_symbol(exc: BaseException) -> tuple[str, int] | None:
    """The variable GTSAM's indeterminate-system message names, ``(symbol character, index)``
    (e.g. ``("x", 18)``), or None. Shared by every place that turns that C++ message into a
    blockgraph error."""
    import re

    m = re.search(r"Symbol: ([a-z])(\d+)", str(exc))
    return (m.group(1), int(m.group(2))) if m else None
