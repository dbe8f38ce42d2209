"""``python -m uavnes export --onnx RUN_DIR [--out DIR]``: a run's actors as ONNX files."""

from __future__ import annotations

import argparse
import os
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uavnes")
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="export a trained run's actors")
    e.add_argument("--onnx", metavar="RUN_DIR", required=True, help="the trained run directory")
    e.add_argument("--out", metavar="DIR", help="where to write (default RUN_DIR/onnx)")
    args = p.parse_args(argv)
    from .torch import export_onnx

    out = args.out or os.path.join(args.onnx, "onnx")
    try:
        paths = export_onnx(args.onnx, out)
    except ValueError as err:
        print(f"uavnes: error: {err}", file=sys.stderr)
        return 1
    for path in paths:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
