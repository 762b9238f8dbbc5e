"""``vsa-cubebot replay FILE.mcap``: republish a bag with its recorded timing, as ``ros2 bag play``."""

import argparse

from ._bag_options import BAG_START, add_topics_argument, add_window_arguments

HELP = 'republish a bag on the active transport with its recorded timing (like ros2 bag play)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='bag file (.mcap) or rosbag2 bag directory (metadata.yaml)')
    parser.add_argument('--rate', '-r', type=float, default=1.0, help='playback speed factor (default 1)')
    parser.add_argument('--loop', '-l', action='store_true', help='play again from the start at the end')
    add_topics_argument(parser)
    add_window_arguments(parser, f'start S seconds after {BAG_START}', f'stop at E seconds after {BAG_START}')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                        help='publish /clock with the bag time (40 Hz when given without a rate, as '
                             'ros2 bag play); a /clock recorded in the bag is then not replayed')
    parser.add_argument('--delay', '-d', type=float, default=0.5, metavar='S',
                        help='wait S seconds after creating publishers before playing (discovery; default 0.5)')
    parser.add_argument('--start-paused', action='store_true',
                        help='start paused (space, the resume service or play_next go on)')
    parser.add_argument('--remap', '-m', nargs='+', default=None, metavar='FROM:=TO',
                        help='publish a recorded topic under another name')
    parser.add_argument('--qos-profile-overrides-path', metavar='FILE', default=None,
                        help='YAML file of topic -> QoS profile (rosbag2 format) replacing the recorded QoS')
    parser.add_argument('--disable-keyboard-controls', action='store_true',
                        help='no keyboard controls even on a terminal')
    parser.add_argument('--transport', choices=('ros', 'dds', 'auto'), default=None,
                        help='middleware (default: $VSA_CUBEBOT_TRANSPORT or auto)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')


def run(args: argparse.Namespace) -> int:
    import signal
    import sys
    import threading

    from ..bags.qos import load_qos_overrides
    from ..bags.reader import BagReader
    from ..bags.replay import Replayer, parse_remaps
    from ..bags.replay_keys import HELP as KEYS_HELP, KeyboardControls, keyboard_available
    from ..bags.replay_services import serve_controls
    from ..transport import create_transport

    remap = parse_remaps(args.remap)
    overrides = load_qos_overrides(args.qos_profile_overrides_path) if args.qos_profile_overrides_path else None
    reader = BagReader(args.bag)
    transport = create_transport('vsa_cubebot_player', backend=args.transport)

    def say(text: str) -> None:
        print(f'\nreplay: {text}', file=sys.stderr, flush=True)

    def progress(bag_ns: int, elapsed_s: float, duration_s: float) -> None:
        if not args.quiet:
            state = 'PAUSED' if player.control.is_paused() else 'RUNNING'
            print(f'\r[{state}] bag time {bag_ns * 1e-9:.3f} s  elapsed {elapsed_s:.2f} / {duration_s:.2f} s'
                  f'  rate {player.control.get_rate():.3g}', end='', file=sys.stderr, flush=True)

    keys = None
    spinner = None
    try:
        player = Replayer(transport, reader, rate=args.rate, loop=args.loop, topics=args.topics,
                          start_s=args.start, end_s=args.end, clock_hz=args.clock,
                          delay_s=args.delay, start_paused=args.start_paused, remap=remap,
                          qos_overrides=overrides, progress=progress)
        for topic in player.stats.skipped_topics:
            print(f'replay: skipping {topic}: unknown type {reader.topics()[topic].ros_type}', file=sys.stderr)
        for topic in sorted(set(overrides or {}) - set(player.publishers)):
            print(f'replay: QoS override for {topic} ignored: not replayed', file=sys.stderr)
        serve_controls(transport, player.control, int(player.times[0]), int(player.times[-1]))
        spinner = threading.Thread(target=transport.spin, name='replay-services', daemon=True)
        spinner.start()
        if keyboard_available() and not args.disable_keyboard_controls:
            keys = KeyboardControls(player.control, notify=say)
            print(f'replay: {KEYS_HELP}', file=sys.stderr)
        if args.start_paused:
            print('replay: paused (space or the resume service starts playing)', file=sys.stderr, flush=True)
        previous = {sig: signal.signal(sig, lambda *_: player.stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            stats = player.run()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    finally:
        if keys is not None:
            keys.close()
        transport.shutdown()
        if spinner is not None:
            spinner.join(timeout=5.0)
    report = reader.report
    print(f'\nreplayed {stats.published} messages ({stats.loops} pass(es)); timing error p99 '
          f'{stats.interval_error_p99_ms():.3f} ms', file=sys.stderr)
    if stats.unsent:
        print(f'replay: {len(stats.unsent)} message(s) could not be sent and were skipped:', file=sys.stderr)
        for item in stats.unsent[:10]:
            print(f'  #{item.index} {item.topic} at {item.offset_s:.6f} s from the start '
                  f'(log time {item.log_time_ns} ns): {item.reason}', file=sys.stderr)
        if len(stats.unsent) > 10:
            print(f'  ... and {len(stats.unsent) - 10} more', file=sys.stderr)
    if report.messages_lost or report.truncated:
        print(f'replay: the bag is damaged: {report.messages_lost} messages lost'
              + (' (estimate)' if report.lost_estimated else '') + ('; truncated' if report.truncated else ''),
              file=sys.stderr)
    return 0
