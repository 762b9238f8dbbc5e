"""``vsa-cubebot analyze FILE.mcap [--json] [--plots DIR]``: offline analysis of a bag."""

import argparse
import json
import sys

from ._bag_options import add_window_arguments

HELP = 'analyse a bag: drawing metrics, step responses, static stiffness, joint states'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='bag file (.mcap, also a killed recorder\'s .mcap.part) or rosbag2 directory')
    parser.add_argument('--json', action='store_true', help='print the result as JSON (report.json trial fields)')
    parser.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    add_window_arguments(parser, 'ignore messages before S seconds from the bag start',
                         'ignore messages after E seconds from the bag start')
    parser.add_argument('--name', default=None, help='trial name (default: the file name without .mcap)')


def run(args: argparse.Namespace) -> int:
    from ..analysis.bag_analysis import NEEDS, analyze_bag, json_safe, summary_lines
    from ..bags.window import check_window
    check_window(args.start, args.end)

    def progress(count: int) -> None:
        print(f'  read {count} messages ...', file=sys.stderr, flush=True)

    result = analyze_bag(args.bag, plots_dir=args.plots, start_s=args.start, end_s=args.end,
                         name=args.name, progress=progress)
    visual = _visualization(args, result)
    if args.json:
        out = result.to_json()
        if visual is not None:
            out['visualization'] = json_safe(visual)
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        lines = summary_lines(result)
        if visual is not None:
            lines += visualization_lines(visual)
        print('\n'.join(lines))
    if not result.analysed and visual is None:
        needs = '; '.join(f'{k} needs {", ".join(v)}' for k, v in NEEDS.items())
        print(f'vsa-cubebot analyze: nothing to analyse in {args.bag} ({needs})', file=sys.stderr)
        return 2
    return 0


def _visualization(args: argparse.Namespace, result):
    """The bag's robot, TF and markers (viz/bag_scene.py), or None without any of those topics; the
    topics it covers leave the "skipped" list."""
    from ..topics import DRAWING_LIVE, DRAWING_SCENE, ROBOT_DESCRIPTION, SERVO_MARKERS, TF, TF_STATIC, TRACKING_ERROR
    from ..viz.bag_scene import read_scene, visual_summary
    # the topics the visualization summary reads (what RViz / Foxglove / `vsa-cubebot render` draw)
    viz_topics = (ROBOT_DESCRIPTION, TF, TF_STATIC, DRAWING_SCENE, DRAWING_LIVE, TRACKING_ERROR, SERVO_MARKERS)
    present = [row['topic'] for row in result.topics if row['topic'] in viz_topics]
    if not present:
        return None
    try:
        summary = visual_summary(read_scene(args.bag, args.start, args.end))
    except Exception as exc:  # noqa: BLE001 - a damaged viz topic must not hide the analysis
        summary = {'problem': f'{type(exc).__name__}: {exc}'}
    result.skipped = [s for s in result.skipped if s['topic'] not in viz_topics]
    summary['topics'] = present
    return summary


def visualization_lines(v) -> list:
    lines = []
    robot = v.get('robot')
    if robot:
        lines.append(f'robot: {robot["name"]} ({robot["links"]} links, root {robot["root_link"]}, moving joints '
                     + ', '.join(robot['moving_joints']) + ')')
    if v.get('tf_frames') or v.get('tf_static_frames'):
        rate = v.get('tf_rate_hz')
        lines.append('tf: ' + ', '.join(v.get('tf_frames', [])) + (f' at {rate:.1f} Hz' if rate else '')
                     + '; static: ' + ', '.join(v.get('tf_static_frames', [])))
    if v.get('marker_namespaces'):
        lines.append('markers: ' + ', '.join(f'{ns} ({n} id{"s" if n != 1 else ""})'
                                             for ns, n in v['marker_namespaces'].items()))
    if 'pen_tip_tf_vs_topic_max_m' in v:
        lines.append(f'pen tip from TF vs /vsa_cube_sim/pen_tip: max {v["pen_tip_tf_vs_topic_max_m"]:.3g} m over '
                     f'{v["pen_tip_samples_with_tf"]} of {v["pen_tip_samples"]} samples')
    if 'problem' in v:
        lines.append(f'problem: visualization topics: {v["problem"]}')
    return lines
