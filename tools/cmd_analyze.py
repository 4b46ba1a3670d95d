"""``nlk analyze LOG... [--out DIR]``: per-curve statistics of driving logs (CLI only)."""

from __future__ import annotations


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("analyze", help="per-curve statistics of driving logs, compared in one table")
    p.add_argument("logs", nargs="+", metavar="LOG", help="nlk-log/1 files (.csv, .csv.gz, .parquet)")
    p.add_argument("--out", metavar="DIR", help="write curves.csv, logs.csv and PNG figures here")
    p.set_defaults(func=run)


def run(args) -> int:
    from nlk.calibration.analysis import analyze

    analyze(args.logs, out=args.out)
    return 0
