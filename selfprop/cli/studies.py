"""``selfprop calibrate``, ``selfprop waiting`` and ``selfprop paths``: the studies behind
the verdict's thresholds (workflows/studies/calibration.py), the step duration of the
reproduction's sweeps (workflows/studies/waiting.py) and its path to gamma_c
(workflows/studies/paths.py)."""

from __future__ import annotations

import argparse
from typing import Any

from selfprop.errors import SceneError


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from selfprop.files import writable_dir
    from selfprop.workflows.studies.calibration import run_calibration

    out = writable_dir(args.output)
    for path in run_calibration(out, quick=args.quick, force=args.force):
        print(path)
    return 0


def _sweep_study(args: argparse.Namespace, study: Any, plan_of: Any) -> int:
    """A study of sweeps (waiting, paths): its options checked, its folder's ownership,
    then its runs (or, with --analyse, its analysis of the runs already there)."""
    from selfprop.files import writable_dir

    for key, value in (("--seeds", args.seeds), ("--workers", args.workers)):
        if value < 1:
            raise SceneError(key, value, "must be >= 1", f"give {key} 3, say")
    out = writable_dir(args.output)
    study.check_output(out, args.force)
    plan = plan_of(range(1, args.seeds + 1))
    res = study.analyse(out, plan) if args.analyse else study.run(out, plan, force=args.force, workers=args.workers)
    for line in study.summary_lines(res):
        print(line)
    return 1 if res["failures"] else 0


def _cmd_waiting(args: argparse.Namespace) -> int:
    from selfprop.workflows.studies import waiting

    durations = waiting.parse_durations(args.durations)
    return _sweep_study(args, waiting, lambda seeds: waiting.make_plan(durations, seeds))


def _cmd_paths(args: argparse.Namespace) -> int:
    from selfprop.workflows.studies import paths

    return _sweep_study(args, paths, lambda seeds: paths.make_plan(seeds=seeds))


def _sweep_study_options(parser: Any, name: str, seeds: int, per: str, workers: int) -> None:
    parser.add_argument("-o", "--output", default=name, help=f"output directory (default ./{name})")
    parser.add_argument("--seeds", type=int, default=seeds, help=f"seeds 1..K per {per} (default %(default)s)")
    parser.add_argument("--workers", type=int, default=workers, help=f"chains at a time (default {workers})")
    parser.add_argument("--force", action="store_true", help="redo finished runs, write beside foreign files")
    parser.add_argument("--analyse", action="store_true",
                        help=f"no runs: {name}.json and the figure from the sweep tables of an earlier run in DIR")


def register(sub: Any) -> None:
    c = sub.add_parser("calibrate", help="the measurements behind the verdict's thresholds (docs/measurement.md)",
                       description="Measure the error bars and the stationarity test on series of known "
                                   "autocorrelation time and on long runs, and the within-run errors against "
                                   "the scatter of seeds: the tables of docs/measurement.md.",
                       epilog="example:\n  selfprop calibrate -o calibration")
    c.add_argument("-o", "--output", default="calibration", help="output directory (default ./calibration)")
    c.add_argument("--quick", action="store_true", help="fewer replicas and shorter runs: a look, not the tables")
    c.add_argument("--force", action="store_true",
                   help="write into a directory holding files selfprop did not write (they are kept)")
    c.set_defaults(func=_cmd_calibrate)

    from selfprop.workflows.studies.waiting import DURATIONS, SEEDS

    w = sub.add_parser("waiting", help="gamma_c and the hysteresis width against the step duration",
                       description="How long a gamma step must wait: gamma_c up and down and the hysteresis width "
                                   "at the reproduction's hysteresis point, one sweep per step duration "
                                   "(docs/reproduction.md).",
                       epilog="examples:\n  selfprop waiting -o waiting --workers 2\n"
                              "  selfprop waiting -o waiting --analyse        # the figure again, no runs")
    w.add_argument("--durations", default=",".join(f"{t:g}" for t in DURATIONS),
                   help="step durations t_step, comma-separated (default %(default)s)")
    _sweep_study_options(w, "waiting", len(SEEDS), "duration", 1)
    w.set_defaults(func=_cmd_waiting)

    from selfprop.workflows.studies import paths

    p = sub.add_parser("paths", help="gamma_c by a fine ramp and by the reproduction's coarse pass and refinement",
                       description="Whether gamma_c depends on the path taken to it: at several (L, C, a) points, "
                                   "a fine ramp (gamma steps of 0.5) and the reproduction's coarse pass in steps of 2 "
                                   "with refined legs, at the same step duration and seeds (docs/reproduction.md).",
                       epilog="examples:\n  selfprop paths -o paths --workers 2\n"
                              "  selfprop paths -o paths --analyse        # paths.json and the figure again, no runs")
    _sweep_study_options(p, "paths", len(paths.SEEDS), "point", 2)
    p.set_defaults(func=_cmd_paths)
