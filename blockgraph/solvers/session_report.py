"""The record of one incremental update (shared by the satellite and UAV sessions)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["UpdateReport", "UNCONVERGED_NOTICE"]

#: attribute set on the sessions' "not converged" log records: ``blockgraph update`` reports an
#: unconverged step itself (console and report.json) and drops these records
UNCONVERGED_NOTICE = "blockgraph_unconverged_notice"


@dataclass(frozen=True)
class UpdateReport:
    """What one update did: iterations, touched points and bias blocks, timing (s), convergence;
    ``fallback``: why the incremental update was replaced by a batch re-solve (None: it was not)."""

    kind: str
    iterations: int
    touched_points: int
    touched_blocks: int
    converged: bool
    max_step_px: float
    max_step_m: float
    update_s: float
    isam2_s: float
    fallback: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)
