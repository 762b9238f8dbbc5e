"""A real recorder SIGKILLed mid-run, shared by the bag tests that read or repair what it leaves."""

import signal
import subprocess
import sys
import time
from pathlib import Path

PEER = str(Path(__file__).resolve().parent / 'bags_peer.py')


def sigkilled_recording(env, out, min_bytes, timeout=60.0, cwd=None):
    """``vsa-cubebot record -o out /joint_states`` (4 KiB chunks every 0.3 s) while bags_peer.py
    publishes 4000 joint states at 1 kHz; SIGKILL once ``out``.part holds ``min_bytes`` (waited
    for, not slept: on a loaded machine the publisher may start late). Returns the .part path."""
    rec = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'record', '-o', str(out), '/joint_states',
                            '--quiet', '--chunk-size', '4096', '--chunk-interval', '0.3'], env=env, cwd=cwd,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, PEER, 'publish', '4000', '1000', '--wait-subs', '1', '--linger', '0.5'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = Path(str(out) + '.part')
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (not part.is_file() or part.stat().st_size < min_bytes):
        time.sleep(0.005)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    pub.communicate(timeout=max(30.0, timeout / 2))
    return part
