"""``blockgraph demo``: simulate a satellite block with known truth, adjust it, report."""

from __future__ import annotations

from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="simulate a small block with known truth and adjust it")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    print("demo: pending the simulator")
    return 0
