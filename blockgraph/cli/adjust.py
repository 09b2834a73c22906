"""``blockgraph adjust satellite|frame ...``: the adjustment commands."""

from __future__ import annotations

from typing import Any


def register(sub: Any) -> None:
    from blockgraph.cli import adjust_frame, adjust_pushbroom, adjust_satellite

    p = sub.add_parser(
        "adjust",
        help="adjust a block: satellite RPC images, rigorous pushbroom models or UAV frame cameras",
        description="Adjust a block of images against GCPs and tie points. Choose the kind of block.",
    )
    asub = p.add_subparsers(dest="adjust_kind", metavar="KIND", required=True)
    adjust_satellite.register_adjust(asub)
    adjust_pushbroom.register_adjust(asub)
    adjust_frame.register_adjust(asub)
