"""``vsa-cubebot render BAG [--out FILE.png|FILE.gif] [--start S --end E] [--fps F]``: a picture of a bag.

Draws the arm (TF + the URDF on /robot_description), the surface, the desired and drawn paths and
the stiffness ellipsoids from the bag alone, with matplotlib 3D (:mod:`..viz.render`): ``.png`` =
a still at the end of the window, ``.gif`` = an animation of it.
"""

import argparse
import sys

from ._bag_options import add_window_arguments

HELP = 'draw a bag (arm, surface, paths, stiffness ellipsoids) as a PNG still or a GIF animation'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='bag file (.mcap) or rosbag2 directory with /robot_description and /tf')
    parser.add_argument('--out', default=None, metavar='FILE',
                        help='FILE.png (still) or FILE.gif (animation); default: the bag name with .png')
    add_window_arguments(parser, 'window start, s of header-stamp time from the first /tf stamp',
                         'window end, s (see --start)')
    parser.add_argument('--fps', type=float, default=20.0, help='GIF frames per second of bag time (default 20)')


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..bags.window import check_window
    from ..errors import InputError
    from ..viz.render import render
    check_window(args.start, args.end, origin='the first /tf stamp')
    bag = Path(args.bag)
    if not bag.exists():
        raise InputError('bag', str(bag), 'an existing .mcap file or bag directory')
    out = Path(args.out) if args.out else bag.with_suffix('.png')

    def progress(done: int, total: int) -> None:
        if done == total or done % 20 == 0:
            print(f'  frame {done}/{total}', file=sys.stderr, flush=True)

    result = render(bag, out, start_s=args.start, end_s=args.end, fps=args.fps, progress=progress)
    print(f'{result.path}: {result.frames} frame(s), {result.size[0]}x{result.size[1]} px, '
          f'{result.seconds:.1f} s')
    return 0
