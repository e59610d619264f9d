"""The ``sdjax`` command line. Thin: every command calls into the library."""

from __future__ import annotations

import argparse
import json
import sys


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 8:
        raise argparse.ArgumentTypeError(f"expected an integer >= 8, got {value}")
    return value


def _demo(args: argparse.Namespace) -> int:
    from sdjax.demo import run_geometry_demo

    summary = run_geometry_demo(args.workdir, height=args.height, width=args.width)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.workdir}/geometry_demo.png and {args.workdir}/geometry_demo.json")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sdjax",
        description="Semantics-driven unsupervised monocular depth and ego-motion, in JAX.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    demo = sub.add_parser(
        "demo",
        help="warp an analytic street scene with its exact depth and pose (geometry check)",
        description="Renders three frames of an analytic street scene, warps t-1 and t+1 "
        "into t with reproject + bilinear sampling, and writes a figure and JSON summary.",
    )
    demo.add_argument("--workdir", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--height", type=_positive_int, default=96, help="image height (default: 96)")
    demo.add_argument("--width", type=_positive_int, default=320, help="image width (default: 320)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
