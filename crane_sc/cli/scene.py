"""``crane-sc scene BAG --at T [T ...]``: the crane as crane_markers showed it at the given times of a recorded run
(``crane_bringup --bag``), drawn headless from the bag's /crane/markers (crane_sc.viz.render)."""
from __future__ import annotations

import math
import os

from .common import CLIError


def add_parser(sub) -> None:
    ap = sub.add_parser("scene", help="draw the crane's markers of a bag at given times",
                        description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="rosbag2 directory with /crane/markers (crane_bringup --bag records it)")
    ap.add_argument("--at", nargs="+", type=float, required=True, metavar="T",
                    help="s after the first /crane/markers message on the node clock (the markers' stamps: sim "
                         "time in a sim-time run), one panel each")
    ap.add_argument("--out", help="PNG file (default: the bag directory's name with _scene.png)")
    ap.add_argument("--title", default="", help="figure title")
    ap.set_defaults(run=run)


def run(args) -> int:
    if not all(math.isfinite(t) and t >= 0.0 for t in args.at):
        raise CLIError(f"--at takes times in s from 0, got {args.at}")
    from ..bringup.bag import BagError, is_bag, read_bag
    from ..interfaces import topic
    from ..nodes.crane_markers import from_markers
    from ..viz.render import scene_figure

    name = topic("markers").name
    if not is_bag(args.bag):
        raise CLIError(f"{args.bag} is not a rosbag2 directory")
    try:
        rows = read_bag(args.bag, (name,)).get(name, [])
    except BagError as exc:
        raise CLIError(str(exc)) from None
    if not rows:
        raise CLIError(f"{args.bag} holds no {name} (record with crane_bringup --bag, which starts crane_markers)")
    stamped = [(m.markers[0].header.stamp.sec + 1e-9 * m.markers[0].header.stamp.nanosec, m)
                for _, m in rows if m.markers]
    if not stamped:
        raise CLIError(f"{args.bag}: every {name} message is empty")
    t0, end = stamped[0][0], stamped[-1][0] - stamped[0][0]
    frames = []
    for t in args.at:
        if t > end + 1.0:
            raise CLIError(f"--at {t:g} s is after the last {name} message ({end:.1f} s)")
        _, arr = min(stamped, key=lambda r: abs(r[0] - t0 - t))
        frames.append((t, from_markers(arr.markers)))
    out = args.out or os.path.normpath(args.bag) + "_scene.png"
    print(scene_figure(frames, out, args.title))
    return 0
