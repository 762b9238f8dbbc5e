"""``torque_arm_sim`` serving several controllers in turn: ``bench_servo_loop.py --shared-loop``.

The same sim node (physics, timer, QoS, latency bookkeeping), but its joint states go to one
partner at a time: partner k reads ``/<partners[k]>/joint_states`` and answers on
``/<partners[k]>/<controller_name>/commands`` (the bench remaps each controller's topics). Wall
time is cut into segments of ``segment_s``, served in rounds of K segments (K partners), every
partner once a round: 0 1 .. K-1, then 0 K-1 .. 1, and again, so each partner follows both its
neighbours in the list equally often (every other partner, for 2 or 3). The others wait idle in
the same machine. Host steal, other processes and the kernel's own work then fall on every
partner alike, however they come in time, instead of on whichever partner's run they hit::

    python bench/shared_loop_sim.py --transport dds --ros-args -p partners:="['echo','servo']" \\
        -p segment_s:=1.0 -p latency_file:=/tmp/lat.npz

A partner's commands are applied while it is the one served, and afterwards only those that answer a
state of its last segment that it had not answered yet (the late answer to its last state): a
controller's watchdog repeating its last command while it waits is dropped, as is anything else it
sends, and counted (``idle_commands``, per partner). ``latency_file`` also gets ``segment_start_ns``
(the wall time of each switch, ns) and ``segment_partner`` (the partner index from then on), with
``partners``: the bench attributes every state stamp, missed stamp and latency sample to its partner
with them.
"""

import functools
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from vsa_cubebot_control.errors import InputError  # noqa: E402
from vsa_cubebot_control.nodes._effort_commands import command_source_stamp_ns  # noqa: E402
from vsa_cubebot_control.nodes.torque_arm_sim import TorqueArmSimNode  # noqa: E402
from vsa_cubebot_control.topics import JOINT_STATES  # noqa: E402
from vsa_cubebot_control.transport import QoS, Transport, run_node  # noqa: E402
from vsa_cubebot_control.transport.messages import Float64MultiArray, JointState  # noqa: E402


def partner_of_segment(segment: int, count: int) -> int:
    """Partner index of segment ``segment`` of ``count`` partners: rounds 0 1 .. K-1 and 0 K-1 .. 1 in turn."""
    j = segment % count
    return j if (segment // count) % 2 == 0 else -j % count


class SharedLoopSimNode(TorqueArmSimNode):
    """The torque-arm sim whose joint states go to one partner per ``segment_s`` (module docstring)."""

    def __init__(self, transport: Transport) -> None:
        super().__init__(transport)
        partners = transport.declare_parameter('partners', ['echo'], type_='string_array', read_only=True,
                                               description='controllers served in turn (topic prefixes)')
        segment_s = transport.declare_parameter('segment_s', 1.0, read_only=True, range_=(0.01, 3600.0),
                                                description='how long each partner is served in turn (s)')
        if not partners or len(set(partners)) != len(partners) or not all(p.isidentifier() for p in partners):
            raise InputError('partners', partners, 'distinct names of letters, digits and _ (topic prefixes)')
        self.partners = list(partners)
        controller = transport.get_parameter('controller_name')
        self._segment_ns = int(round(segment_s * 1e9))
        self._pubs = [transport.create_publisher(JointState, f'/{p}{JOINT_STATES}', QoS.STREAM) for p in partners]
        for k, p in enumerate(partners):
            transport.create_subscription(Float64MultiArray, f'/{p}/{controller}/commands',
                                          functools.partial(self._on_partner_command, k), QoS.LATEST)
        self._origin_ns = 0
        self._active = -1
        self._served_since = [0] * len(partners)       # wall ns: the start of each partner's last segment
        self._answered_by = [0] * len(partners)        # wall ns: the newest state stamp each one answered
        self._switches: list = []                      # (wall ns, partner index) of each switch: ~1 per segment_s
        self.idle_commands = [0] * len(partners)

    def _publish_state(self, tau: np.ndarray) -> None:
        now = time.time_ns()                 # <= the state's stamp, taken by the base class next
        if not self._origin_ns:
            self._origin_ns = now
        k = partner_of_segment((now - self._origin_ns) // self._segment_ns, len(self.partners))
        if k != self._active:
            self._active = k
            self._served_since[k] = now
            self.state_pub = self._pubs[k]
            self._switches.append((now, k))
        super()._publish_state(tau)

    def _on_partner_command(self, k: int, msg: Float64MultiArray) -> None:
        source = command_source_stamp_ns(msg.layout.dim) or 0
        if k != self._active and (source < self._served_since[k] or source <= self._answered_by[k]):
            self.idle_commands[k] += 1       # not an answer to a state of its last segment it had not answered
            return
        self._answered_by[k] = max(self._answered_by[k], source)
        self._on_command(msg)

    def latency_record(self) -> dict:
        record = super().latency_record()
        switches = np.array(self._switches, dtype=np.int64).reshape(-1, 2)
        record.update(segment_start_ns=switches[:, 0], segment_partner=switches[:, 1],
                      partners=np.array(self.partners), idle_commands=np.array(self.idle_commands))
        return record


if __name__ == '__main__':
    sys.exit(run_node(SharedLoopSimNode, sys.argv[1:], 'torque_arm_sim'))
