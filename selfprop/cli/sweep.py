"""``selfprop sweep``, ``selfprop status`` and ``selfprop reproduce``."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_sweep(args: argparse.Namespace) -> int:
    from selfprop.errors import SceneError
    from selfprop.files import writable_dir
    from selfprop.workflows.chain import build_chains
    from selfprop.workflows.options import check_scheduler, check_workers
    from selfprop.workflows.spec import load_sweep
    from selfprop.workflows.sweep import run_sweep

    if args.np < 1:
        raise SceneError("--np", args.np, "must be >= 1", "give the number of MPI ranks per run")
    check_workers(args.workers, "--workers")
    check_scheduler(args.scheduler, "--scheduler")
    spec = load_sweep(args.sweep)
    out = writable_dir(args.output)
    chains = build_chains(spec, out, args.np)  # validates every scene before anything runs
    refine = f", then refined near each transition in steps of {', '.join(f'{r:g}' for r in spec.refine)}" \
        if spec.refine else ""
    print(f"sweep '{spec.name}': {len(chains)} chains x {len(chains[0].steps)} steps{refine} -> {out}")
    res = run_sweep(spec, out, force=args.force, workers=args.workers, scheduler=args.scheduler, np_ranks=args.np,
                    progress=args.quietness == 0)
    reused = sum(r.reused for r in res.chains)
    print(f"{len(res.table)} steps in {res.wall_time_s:.1f} s ({reused} reused); table: {out / 'sweep.parquet'}")
    for f in res.failures:
        print(f"FAILED chain {f.identity} {f.point} in {f.failed_dir}: {f.failure}")
    return 1 if res.failures else 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from selfprop.analysis.phase import bound_text
    from selfprop.files import writable_dir
    from selfprop.workflows.options import check_scheduler, check_workers
    from selfprop.workflows.studies.reproduce import reproduce

    check_workers(args.workers, "--workers")
    check_scheduler(args.scheduler, "--scheduler")
    out = writable_dir(args.output)
    report = reproduce("full" if args.full else "quick", out, force=args.force, workers=args.workers,
                       scheduler=args.scheduler, movie=args.movie, progress=args.quietness == 0)
    print(f"report: {out / 'report.md'}  (wall time {report['wall_time_s']:.0f} s)")
    if "movie" in report:
        print(f"movie: {report['movie']}")
    print("cost: " + ", ".join(f"{k} {v:.1f} s" for k, v in report["cost_breakdown_s"].items()))
    print(f"C0 = {report['C0']:.3f} +- {report['C0_err']:.3f}")
    for rec in report["gamma_c"]:
        where = f"gamma_c(L={rec['L']:g}, C={rec['C']:.3f}, a={rec['a']:g}, {rec['direction']})"
        if not rec["found"]:  # no crossing inside the swept range (in every seed): a bound
            print(f"{where} {bound_text(rec)} ({rec.get('n_found', 0)} of {rec.get('n_seeds', 1)} seeds "
                  "found one inside the range)")
            continue
        seeds = f" ({rec['n_seeds']} seeds)" if rec.get("n_seeds", 1) > 1 else ""
        print(f"{where} = {rec['gamma_c']:.2f} +- {rec['gamma_c_err']:.2f}{seeds}")
    return 0


def _cmd_status(args: argparse.Namespace) -> int:
    from selfprop.files import check_path
    from selfprop.workflows.status import sweep_status

    status = sweep_status(check_path("SWEEP_DIR", args.sweep_dir))
    for chain in status.chains:
        print(chain.line())
    print(status.total_line())
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("sweep", help="run a sweep file (grid axes and a continuation axis)")
    s.add_argument("sweep", help="sweep TOML file")
    s.add_argument("-o", "--output", required=True, help="sweep directory")
    s.add_argument("--force", action="store_true",
                   help="redo completed runs too, and write beside files selfprop did not write (they are kept)")
    s.add_argument("--workers", type=int, default=None, help="parallel chains (default: one per core)")
    s.add_argument("--scheduler", default=None, help="dask.distributed scheduler ADDRESS")
    s.add_argument("--np", type=int, default=1, help="MPI ranks per run")
    s.set_defaults(func=_cmd_sweep)

    st = sub.add_parser("status", help="chains of a sweep directory: done, running, failed, reused")
    st.add_argument("sweep_dir", metavar="SWEEP_DIR", help="the -o directory of selfprop sweep")
    st.set_defaults(func=_cmd_status)

    r = sub.add_parser("reproduce", help="run the study's six experiments; figures and report")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true",
                   help="reduced resolution: the phase diagram at L = 15, C = 0.3-0.75; about 2 minutes on 2 cores "
                        "(default)")
    g.add_argument("--full", action="store_true",
                   help="the study's resolution: L = 15, 20, 25, C = 0.1-0.8, a = 0.1 and 1; about 13 minutes on 2 "
                        "cores")
    r.add_argument("-o", "--output", default="reproduction", help="output directory")
    r.add_argument("--force", action="store_true", help="redo completed runs too")
    r.add_argument("--workers", type=int, default=None)
    r.add_argument("--scheduler", default=None, help="dask.distributed scheduler ADDRESS")
    r.add_argument("--movie", action="store_true", help="also OUT/vortex.gif: the vortex forming (fig5's run)")
    r.set_defaults(func=_cmd_reproduce)
