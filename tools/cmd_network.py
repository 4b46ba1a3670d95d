"""``nlk network build``: rebuild the test highway's SUMO files from its section table."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser("network", help="SUMO networks of the project",
                       description="Build the 23-section test highway (plain XML -> netconvert -> .net.xml, "
                                   "sections.csv, routes and .sumocfg).")
    nsub = p.add_subparsers(dest="network_command", metavar="ACTION", required=True)
    b = nsub.add_parser("build", help="rebuild the test highway files (byte-identical to the shipped ones)")
    b.add_argument("--out", metavar="DIR", help="output folder (default: the package's own test_highway folder)")
    b.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from nlk.networks import build_test_highway

    paths = build_test_highway(args.out)
    for key, path in paths.items():
        print(f"{key:9s} {path}")
    return 0
