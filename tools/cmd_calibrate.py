"""``nlk calibrate LOG... -o PROFILE.json [--report DIR]``: fit a driver profile (CLI only)."""

from __future__ import annotations


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="fit a driver profile to driving logs (closed-loop output error)")
    p.add_argument("logs", nargs="+", metavar="LOG", help="nlk-log/1 files (.csv, .csv.gz, .parquet)")
    p.add_argument("-o", "--output", required=True, metavar="PROFILE.json", help="profile to write")
    p.add_argument("--report", metavar="DIR", help="write comparison figures and a Table 4.1-like table here")
    p.add_argument("--name", help="profile name (default: the output file's stem)")
    p.add_argument("--max-iterations", type=int, default=8, metavar="N",
                   help="largest number of trust-region iterations of the closed-loop fit (default 8)")
    p.add_argument("--behaviour-runs", type=int, default=None, metavar="N",
                   help="noise realisations of the fitted profile driven over each log's road to compare its "
                        "SDLP, reversal rates and curve statistics with the log (default 5; 0: skip)")
    p.set_defaults(func=run)


def run(args) -> int:
    from nlk.calibration.calibrate import calibrate

    if args.max_iterations < 1:
        from nlk.plugin.errors import NLKError

        raise NLKError(f"--max-iterations must be at least 1, got {args.max_iterations}")
    extra = {}
    if args.behaviour_runs is not None:
        if args.behaviour_runs < 0:
            from nlk.plugin.errors import NLKError

            raise NLKError(f"--behaviour-runs must be 0 or more, got {args.behaviour_runs}")
        extra["behaviour_runs"] = args.behaviour_runs       # else the library's default
    calibrate(args.logs, out=args.output, report_dir=args.report, name=args.name, max_nfev=args.max_iterations,
              **extra)
    return 0
