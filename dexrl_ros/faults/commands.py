"""``dexrl faults run``: the crash campaign (issue 7). Exit 0 only when every promise held; the
last line printed is the summary."""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers):
    p = subparsers.add_parser("faults", help="fault campaign: kill -9 random nodes of the graph and check its promises")
    sub = p.add_subparsers(dest="faults_command", metavar="SUBCOMMAND")
    r = sub.add_parser("run", help="run the crash campaign")
    r.add_argument("--full", action="store_true", help="the full campaign (50 kills, longer dwell times)")
    r.add_argument("--kills", type=int, default=None, help="number of kills (default 5, --full: 50)")
    r.add_argument("--seed", type=int, default=0, help="seed of the victims, moments, injections and the graph")
    r.add_argument("--backend", choices=("mujoco", "kinematic"), default="mujoco")
    r.add_argument("--workdir", type=Path, default=None,
                   help="folder for logs, bags, checkpoint (default: a new temp dir)")
    r.add_argument("--thesis-grid", action="store_true",
                   help="the learner on the thesis grid (D = 675) instead of 3x3x2 x 2x2")
    r.add_argument("--quiet", action="store_true", help="only the table and the summary line")
    r.set_defaults(func=_cmd_run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _cmd_run(args):
    from dexrl_ros.faults.campaign import Settings, run

    kills = args.kills if args.kills is not None else (50 if args.full else 5)
    if kills < 1:
        print("dexrl faults run: --kills must be >= 1", file=sys.stderr)
        return 2
    s = Settings(kills=kills, seed=args.seed, backend=args.backend, workdir=args.workdir, verbose=not args.quiet,
                 thesis_grid=args.thesis_grid)
    if args.full:
        s.dwell = (1.0, 4.0)
        s.down = (0.3, 1.5)
    return run(s)
