"""``vsa-cubebot export BAG --csv DIR [--topics ...] [--start S --end E]``: one CSV per topic."""

import argparse

from ._bag_options import BAG_START, add_topics_argument, add_window_arguments

HELP = 'export a bag to CSV: one file per topic, PlotJuggler-style flattened columns, sim time first'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='bag file (.mcap, also a killed recorder\'s .mcap.part) or rosbag2 directory')
    parser.add_argument('--csv', required=True, metavar='DIR', help='directory for the CSV files (created)')
    add_topics_argument(parser)
    add_window_arguments(parser, f'only messages from S seconds after {BAG_START}',
                         f'only messages up to E seconds after {BAG_START}')
    parser.add_argument('--quiet', action='store_true', help='no line per file')


def msg_doc_units() -> dict:
    """topic -> {field path: unit} from the msg_docs/ tables (``| `field` | unit | meaning |``)."""
    import re

    from ..config_files import share_file
    from ..errors import ConfigError
    try:
        folder = share_file('msg_docs/README.md').parent
    except ConfigError:  # no msg_docs installed: no units
        return {}
    units: dict = {}
    row = re.compile(r'^\|\s*`([^`]+)`\s*\|\s*([^|]*?)\s*\|')
    for page in sorted(folder.glob('*.md')):
        if page.name == 'README.md':
            continue
        topic = '/' + page.stem.replace('__', '/')
        fields = {}
        for line in page.read_text(encoding='utf-8').splitlines():
            match = row.match(line)
            if match and match.group(1) != 'field':
                fields[match.group(1)] = match.group(2)
        units[topic] = fields
    return units


def run(args: argparse.Namespace) -> int:
    import sys

    from ..bags.export import export_csv

    def progress(entry) -> None:
        if not args.quiet:
            print(f'  {entry.file}: {entry.messages} messages, {entry.columns} columns', file=sys.stderr)

    result = export_csv(args.bag, args.csv, topics=args.topics, start_s=args.start, end_s=args.end,
                        units=msg_doc_units(), progress=progress)
    report = result.report
    total = sum(t.messages for t in result.topics)
    print(f'exported {total} messages on {len(result.topics)} topics to {args.csv} '
          f'(time column: {result.time_source})', file=sys.stderr)
    for topic, reason in sorted(result.skipped.items()):
        print(f'export: skipped {topic}: {reason}', file=sys.stderr)
    for entry in result.topics:
        for problem in entry.problems:
            print(f'export: {entry.topic}: {problem}', file=sys.stderr)
    if report.damaged:
        ranges = ', '.join(f'{a * 1e-9:.3f}..{b * 1e-9:.3f} s' for a, b in report.lost_ranges)
        print(f'export: the bag is damaged: {report.messages_lost} messages lost'
              + (' (estimate)' if report.lost_estimated else '')
              + (f' in {ranges} (bag time)' if ranges else '') + ('; truncated' if report.truncated else ''),
              file=sys.stderr)
        for problem in report.problems:
            print(f'export: {problem}', file=sys.stderr)
    return 0
