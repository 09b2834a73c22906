"""The ``blockgraph`` command line: parses arguments and calls one library function per command.

Each sub-command lives in its own module with a ``register(subparsers)`` function; this module
only assembles them and turns blockgraph errors into a one-line message and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from blockgraph import __version__
from blockgraph.errors import BlockgraphError
from blockgraph.io.outputs import check_no_input_clash, check_output_folder, protected_inputs

EPILOG = """\
examples:
  blockgraph demo                         simulate a satellite and a UAV block with known truth,
                                          adjust each from its files, then add GCPs (update)
  blockgraph adjust satellite --rpc a_RPC.TXT b_RPC.TXT --points points.csv --observations obs.csv --out result/
  blockgraph update result/ --points new_points.csv --observations new_obs.csv
                                          add GCPs to a finished adjustment (iSAM2, no re-solve)
  blockgraph rpc info scene_RPC.TXT       show an RPC model's domain and consistency
  blockgraph rpc project scene.RPB --lon 13.4 --lat 52.5 --h 40

conventions: image coordinates are (col, row), 0-based, pixel centre (GDAL/rpcm);
ground coordinates are lon, lat in degrees and heights above the WGS84 ellipsoid in metres.
"""


def build_parser() -> argparse.ArgumentParser:
    from blockgraph.cli import adjust, demo, rpc_tools, update

    parser = argparse.ArgumentParser(
        prog="blockgraph",
        description="Factor-graph block adjustment for photogrammetry: satellite RPC and pushbroom "
        "images, UAV frame cameras, ground control and tie points in one GTSAM graph.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"blockgraph {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo.register(sub)
    adjust.register(sub)
    rpc_tools.register(sub)
    update.register(sub)
    return parser


def _input_paths(args: argparse.Namespace) -> list[str]:
    """The command's arguments naming existing files or folders (its inputs), but the output
    folder (``--out``, ``update``'s session folder): they must not be overwritten."""
    out: list[str] = []
    for key, v in vars(args).items():
        if key in ("out", "dir", "func", "command"):
            continue
        for x in v if isinstance(v, (list, tuple)) else [v]:
            if isinstance(x, (str, Path)) and str(x) and os.path.exists(x):
                out.append(str(x))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        out = getattr(args, "out", None)
        session = getattr(args, "dir", None) if args.command == "update" else None
        with protected_inputs(_input_paths(args), out=out if out is not None else session):
            if out is not None:
                check_output_folder(out)
            elif args.command == "update" and getattr(args, "dir", None) is not None:
                # (update names a missing or wrong folder itself)
                check_no_input_clash(args.dir, "the session folder")
            return int(args.func(args) or 0)
    except BlockgraphError as exc:
        print(f"blockgraph {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (`blockgraph ... | head`): no traceback; stdout
        # pointed at devnull so that the interpreter's final flush does not fail again
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
