"""``preset_lookup``: joint stiffness trajectory -> module preset trajectory (datasheet curves).

Subscribes ``/circle/stiffness_trajectory`` (plan QoS; 4 shaft joints + 4
``cube<i>_stiffness_virtual_joint``, rad and Nm/rad) and publishes ``/circle/preset_trajectory``
(plan QoS; 4 shaft joints + 4 ``cube<i>_stiffness_preset_virtual_joint``, rad and preset rad). Each
joint's module (``vsa_cube.joint_module_ids`` of ``config/vsa_cube.yaml``) has its own curve,
usable range and firmware preset limit (:class:`..vsa.datasheet.PresetLookup`).

Bad input: malformed trajectories (names, lengths, NaN, times) are rejected (ERROR diagnostic,
nothing forwarded, last good output kept). Stiffness outside the module's usable datasheet range
is clamped to it and reported (WARN diagnostic with the count and the worst request); a preset
beyond the firmware limit is never published (ERROR, rejected).

Parameters: ``vsa_config`` ('' = installed ``config/vsa_cube.yaml``).
"""

import sys
from typing import List, Optional

import numpy as np

from ..errors import VsaCubebotError
from ..transport import QoS, Transport, run_node
from ..transport.messages import JointTrajectory
from ..transport.parameter_table import Param, declare_table
from ..vsa.command_check import command_violation
from ..vsa.module_config import load_vsa_config
from ._diagnostics import OK, WARN, Diagnostics
from ._joint_names import preset_names, shaft_names, stiffness_names
from ._trajectory_msgs import parse_trajectory, trajectory_msg
from ..topics import PRESET_TRAJECTORY, STIFFNESS_TRAJECTORY


#: The node's parameters (declared from here; config/circle_drawing.yaml agrees, tested).
PARAMETERS = (Param('vsa_config', '', "module configuration ('' = installed config/vsa_cube.yaml)", read_only=True),)


class PresetLookupNode:
    def __init__(self, transport: Transport) -> None:
        self.t = transport
        cfg = load_vsa_config(declare_table(transport, PARAMETERS)['vsa_config'] or None)
        self.modules = cfg.joint_modules()
        self.n = len(self.modules)
        self.in_names = shaft_names(self.n) + stiffness_names(self.n)
        self.out_names = shaft_names(self.n) + preset_names(self.n)
        self.pub = transport.create_publisher(JointTrajectory, PRESET_TRAJECTORY, QoS.PLAN)
        self.diag = Diagnostics(transport, f'{transport.node_name}: presets')
        self.diag.set(OK, 'waiting for a stiffness trajectory')
        self.outputs = 0
        transport.create_subscription(JointTrajectory, STIFFNESS_TRAJECTORY, self._on_trajectory, QoS.PLAN)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            t, values = parse_trajectory(msg, self.in_names, 'stiffness trajectory')
        except VsaCubebotError as exc:
            self.diag.reject('stiffness trajectory', str(exc))
            return
        q, k = values[:, :self.n], values[:, self.n:]
        presets = np.empty_like(k)
        clamped = np.zeros_like(k, dtype=bool)
        for j, spec in enumerate(self.modules):
            try:
                res = spec.lookup.preset(k[:, j])
            except VsaCubebotError as exc:
                self.diag.reject('stiffness trajectory', f'joint {j + 1}: {exc}')
                return
            presets[:, j] = res.preset
            clamped[:, j] = res.clamped
        problem = command_violation(q, presets, [s.position_limit for s in self.modules],
                                    [s.preset_limit for s in self.modules])
        if problem:   # presets within the firmware limit, both motors within the position limit
            self.diag.reject('preset trajectory', f'{problem}; not forwarded')
            return
        self.pub.publish(trajectory_msg(self.out_names, t, np.hstack([q, presets]), self.t.now_msg()))
        self.outputs += 1
        values_ = {'points': len(t), 'preset_min_rad': presets.min(axis=0).tolist(),
                   'preset_max_rad': presets.max(axis=0).tolist(), 'clamped_points': int(clamped.sum())}
        if clamped.any():
            j = int(np.argwhere(clamped)[0][1])
            spec = self.modules[j]
            worst = k[:, j][np.argmax(np.abs(k[:, j] - np.clip(k[:, j], spec.usable_min, spec.usable_max)))]
            text = (f'preset trajectory {self.outputs} published; {int(clamped.sum())} stiffness requests outside '
                    f'the usable range clamped (e.g. joint {j + 1}: {worst:.4g} Nm/rad, allowed '
                    f'{spec.usable_min:g}..{spec.usable_max:g})')
            self.t.logger.warning(text, throttle_duration_sec=1.0)
            self.diag.set(WARN, text, values_)
        else:
            self.t.logger.info(f'preset trajectory {self.outputs}: {len(t)} points')
            self.diag.set(OK, f'preset trajectory {self.outputs} published', values_)


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(PresetLookupNode, argv, 'preset_lookup')


if __name__ == '__main__':
    sys.exit(main())
