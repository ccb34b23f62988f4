"""Command line: `python -m vlnrepro reproduce --profile smoke|full|paper [--only NAME ...]`."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="vlnrepro")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("reproduce", help="regenerate tables and figures by running the notebooks")
    rep.add_argument("--profile", default="full", choices=["smoke", "full", "paper"])
    rep.add_argument("--only", nargs="+", default=[], metavar="NAME", help="notebook stems or prefixes")
    rep.add_argument("--data-root", default="../shared/data")
    rep.add_argument("--seed", type=int, default=None)
    rep.add_argument("--force", action="store_true", help="rerun notebooks even if up to date")
    args = parser.parse_args(argv)

    from vlnrepro.experiments.regenerate import report, reproduce

    results = reproduce(args.profile, args.only, args.data_root, args.seed, force=args.force)
    print(report(results))
    return 1 if any(r.status == "failed" for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
