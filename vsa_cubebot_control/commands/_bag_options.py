"""Options the bag commands share (export, replay, analyze, render): the topic selection and the
``--start`` / ``--end`` window, checked by :func:`vsa_cubebot_control.bags.window.check_window`."""

import argparse

BAG_START = 'the first message of the bag'


def add_topics_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                        help='only these topics: names, or regular expressions matched against the whole name')


def add_window_arguments(parser: argparse.ArgumentParser, start_help: str, end_help: str) -> None:
    """``--start S`` and ``--end E`` (s, float, default none) with the command's own help lines."""
    parser.add_argument('--start', type=float, default=None, metavar='S', help=start_help)
    parser.add_argument('--end', type=float, default=None, metavar='E', help=end_help)
