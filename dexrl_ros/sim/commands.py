"""``dexrl sim ...`` commands: render a picture of the hand, plot an episode trace.

- ``dexrl sim render [--out PNG] [--width W --height H] [--camera oblique|side] [--seed N]
  [--config YAML]``: offscreen MuJoCo picture of the hand pinching the object (set
  ``MUJOCO_GL=egl``, or ``osmesa``, on a machine without a display; EGL is the default here).
- ``dexrl sim trace [--backend mujoco|kinematic] [--seed N] [--out PNG] [--policy random|hold|pcontrol]
  [--config YAML]``: run one episode and plot pressure, distance and actions over time.
- ``dexrl sim pressure [--out PNG]``: Fig 4.4, the kinematic pressure model next to the MuJoCo
  hand's measured avg(p) over the tip distance.
- ``dexrl sim widths [--backend ...] [--policy pcontrol|random|hold] [--episodes N]
  [--widths 20,25,...]``: one fixed policy on several object widths (returns, end reasons).
- ``dexrl sim stickslip [--out PNG]``: the stick-slip trace -- a slow grip ramp on the ideal hand,
  with sliding joint friction, and with breakaway friction above it.
"""

import os
import sys


def register(subparsers):
    p = subparsers.add_parser("sim", help="simulated Allegro hand: render a picture, plot an episode trace")
    sub = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    r = sub.add_parser("render", help="offscreen PNG of the hand pinching the object")
    r.add_argument("--out", default="sim_hand.png", help="output PNG path")
    r.add_argument("--width", type=int, default=640)
    r.add_argument("--height", type=int, default=480)
    r.add_argument("--camera", default="side", choices=("oblique", "side", "closeup"))
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--config", default=None, help="sim YAML (default: built-in = config/sim.yaml)")
    r.set_defaults(func=cmd_render)
    t = sub.add_parser("trace", help="run one episode, plot the pressure/distance trace")
    t.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="sim_trace.png", help="output PNG path")
    t.add_argument("--policy", default="random", choices=("random", "hold", "pcontrol"),
                   help="random actions, zero actions, or a simple proportional stabiliser")
    t.add_argument("--config", default=None)
    t.set_defaults(func=cmd_trace)
    pc = sub.add_parser("pressure",
                        help="Fig 4.4: kinematic pressure model vs the MuJoCo hand's avg(p) over tip distance")
    pc.add_argument("--out", default="sim_pressure.png")
    pc.add_argument("--seed", type=int, default=0)
    pc.add_argument("--config", default=None)
    pc.set_defaults(func=cmd_pressure)
    wd = sub.add_parser("widths", help="one fixed policy on several object widths: returns and end reasons")
    wd.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    wd.add_argument("--policy", default="pcontrol", choices=("random", "hold", "pcontrol"))
    wd.add_argument("--episodes", type=int, default=20)
    wd.add_argument("--widths", default="20,25,30,35,40,45", help="comma-separated widths in mm")
    wd.add_argument("--seed", type=int, default=0)
    wd.add_argument("--config", default=None)
    wd.set_defaults(func=cmd_widths)
    ss = sub.add_parser("stickslip", help="stick-slip trace: a slow grip ramp with and without joint friction")
    ss.add_argument("--out", default="sim_stick_slip.png")
    ss.add_argument("--seed", type=int, default=1)
    ss.set_defaults(func=cmd_stickslip)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _mkdir_for(path):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)


def cmd_render(args):
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .render import render_png

    try:
        _mkdir_for(args.out)
        info = render_png(args.out, width=args.width, height=args.height, camera=args.camera, seed=args.seed,
                          config=args.config)
    except ValueError as exc:
        print(f"dexrl sim render: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # GL context problems are environment issues, say what to do
        print(
            f"dexrl sim render: offscreen rendering failed ({type(exc).__name__}: {exc}).\n"
            "Set MUJOCO_GL=egl (Debian: apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0)\n"
            "or MUJOCO_GL=osmesa (apt-get install -y libosmesa6).",
            file=sys.stderr,
        )
        return 1
    print(f"wrote {args.out} ({info})")
    return 0


def cmd_pressure(args):
    from .render import pressure_curve_png

    try:
        _mkdir_for(args.out)
        note = pressure_curve_png(args.out, config=args.config, seed=args.seed)
    except ValueError as exc:
        print(f"dexrl sim pressure: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({note})")
    return 0


def cmd_widths(args):
    from .render import width_sweep

    try:
        widths = [float(x) / 1000.0 for x in args.widths.split(",") if x.strip()]
        rows = width_sweep(args.backend, widths, args.episodes, args.policy, args.config, args.seed)
    except ValueError as exc:
        print(f"dexrl sim widths: {exc}", file=sys.stderr)
        return 2
    print(f"{args.backend} backend, policy {args.policy}, {args.episodes} episodes per width")
    print("width_mm  mean_return  mean_steps  final_avg_p  final_|dx-dx_d|_mm  ends")
    for r in rows:
        print(
            f"{r['width_mm']:8.1f}  {r['mean_return']:11.2f}  {r['mean_steps']:10.1f}  {r['final_avg_p']:11.1f}  "
            f"{r['final_abs_dx_err_mm']:18.2f}  {r['ends']}"
        )
    return 0


def cmd_trace(args):
    from .render import trace_png

    try:
        _mkdir_for(args.out)
        summary = trace_png(args.out, backend=args.backend, seed=args.seed, policy=args.policy, config=args.config)
    except ValueError as exc:
        print(f"dexrl sim trace: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({summary})")
    return 0


def cmd_stickslip(args):
    from .render import stick_slip_png

    _mkdir_for(args.out)
    note = stick_slip_png(args.out, seed=args.seed)
    print(f"wrote {args.out} (largest pressure step per period, counts: {note})")
    return 0
