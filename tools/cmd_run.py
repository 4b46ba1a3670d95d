"""``nlk run [SCENARIO.sumocfg] [options] [-- SUMO options]``: SUMO with NLK-steered egos
(CLI only; the job is nlk.tools.run)."""

from __future__ import annotations

#: How the run's error lines point to the SUMO options (an unknown option is often SUMO's).
_PASS_THROUGH_HINT = "SUMO's own options go after '--': nlk run SCENARIO -- --fcd-output fcd.xml"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("run", help="run SUMO with egos steered by NLK driver profiles",
                              usage="nlk run [SCENARIO.sumocfg] [options] [-- SUMO options...]",
                              description="Run a SUMO scenario (default: the test highway at 75 mph with one "
                                          "ego per built-in profile and light traffic); write 100 Hz logs, "
                                          "a summary table and figures. Options after '--' go to SUMO "
                                          "unchanged (e.g. -- --fcd-output fcd.xml --device.ssm.probability 1 "
                                          "--end 600).")
    p.add_argument("scenario", nargs="?", help="SUMO configuration (.sumocfg); default: the test highway")
    p.add_argument("--profile", action="append", dest="profiles", metavar="P",
                   help="profile (built-in name or JSON path); repeatable")
    p.add_argument("--speed-mph", type=float, default=75.0, help="ego speed on the test highway (default 75)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds from the scenario's begin (default: to the scenario's end, "
                        "or until the egos arrive)")
    p.add_argument("--end", type=float, default=None, metavar="T",
                   help="simulated time at which the run ends, s (SUMO's --end; default: the scenario's <end>)")
    p.add_argument("--step-length", type=float, default=None, help="SUMO step length, 0.01 to 1 s")
    p.add_argument("--traci", action="store_true", help="use TraCI instead of libsumo")
    p.add_argument("--gui", action="store_true", help="run in sumo-gui (through TraCI)")
    p.add_argument("--gui-track", default=None, metavar="ID",
                   help="with --gui: the vehicle the view follows (default: the first ego, then the next)")
    p.add_argument("--gui-view", type=float, default=None, metavar="M",
                   help="with --gui: width of the view in m (default 300)")
    p.add_argument("--gui-path", action="store_true",
                   help="with --gui: draw the followed ego's preferred path ahead of it")
    p.add_argument("--gui-screenshot", type=float, action="append", default=[], metavar="T",
                   help="with --gui: save the view at simulated time T s into the output folder as "
                        "gui-Ts.png; repeatable")
    p.add_argument("--ego", action="append", default=[], metavar="ID", help="steer vehicle ID; repeatable")
    p.add_argument("--ego-share", type=float, default=0.0, metavar="FRACTION",
                   help="steer this fraction of the other vehicles too")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: a new temporary folder)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress display (on a terminal: a bar with the simulated time and an ETA; "
                        "otherwise: a line every 10 s)")
    p.set_defaults(func=run, takes_passthrough=True, error_hint=_PASS_THROUGH_HINT)


def run(args) -> int:
    from nlk.plugin.errors import NLKError
    from nlk.tools import run as scenario
    from nlk.tools.gui import GuiOptions

    if not 0.0 <= args.ego_share <= 1.0:
        raise NLKError(f"--ego-share {args.ego_share}: give a fraction from 0 to 1")
    gui_asked = [o for o, v in (("--gui-track", args.gui_track is not None), ("--gui-path", args.gui_path),
                                ("--gui-screenshot", bool(args.gui_screenshot)),
                                ("--gui-view", args.gui_view is not None)) if v]
    if gui_asked and not args.gui:
        raise NLKError(f"{gui_asked[0]} needs --gui")
    gui = False
    if args.gui:
        view = {} if args.gui_view is None else {"view_m": args.gui_view}
        gui = GuiOptions(track=args.gui_track, path=args.gui_path, screenshots=tuple(args.gui_screenshot), **view)
    res = scenario.run(args.scenario, args.profiles, args.speed_mph, args.seed, args.duration, args.step_length,
                       args.traci, gui, args.ego, args.ego_share, args.out, progress=not args.no_progress,
                       sumo_args=getattr(args, "passthrough", ()), end_s=args.end)
    scenario.print_summary(res["rows"])
    shots = f", {len(res['screenshots'])} screenshot(s)" if res["screenshots"] else ""
    n_logs = sum(len(paths) for paths in res["logs"].values())
    print(f"nlk run: wrote {n_logs} log(s) of {len(res['logs'])} ego(s), summary.csv and {len(res['figures'])} "
          f"figure(s){shots} to "
          f"{res['out']} (SUMO's warnings: {res['sumo_warnings'].name}; collisions: {res['collisions']})")
    print(f"nlk run: {scenario.handback_line(res['events'], len(res['logs']))}")
    return 0
