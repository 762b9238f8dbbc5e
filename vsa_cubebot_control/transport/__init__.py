"""transport: ROS 2 message mirrors, the Transport interface and its rclpy / Cyclone DDS backends.

- :mod:`.messages`: common_interfaces mirrors (cyclonedds IdlStruct), CDR, .msg texts, RIHS01.
- :mod:`.idl`: cyclonedds' IDL layer (IdlStruct, field types) without loading its C bindings.
- :mod:`.interface`: :class:`Transport`, :class:`QoS` and presets (PLAN, STREAM, COMMAND, ...).
- :mod:`.runner`: :func:`run_node`, the ``main()`` of every node (see its docstring and the
  example node in :mod:`.interface`).
- :mod:`.select`: ``--transport ros|dds|auto`` / ``$VSA_CUBEBOT_TRANSPORT`` and :func:`create_transport`.
- :mod:`.dds_backend`, :mod:`.ros_backend`: the two implementations (imported on demand).
- :mod:`.names`, :mod:`.parameters`: ROS 2 naming rules and typed parameters.
- :mod:`.services`: service type mirrors (rosbag2_interfaces) for :meth:`Transport.create_service`.
"""

from .interface import (BEST_EFFORT, KEEP_ALL, KEEP_LAST, RELIABLE, TRANSIENT_LOCAL, VOLATILE, NodeLogger,
                        Publisher, QoS, ReceivedInfo, Service, Subscription, Timer, TopicInfo, Transport)
from .parameters import SetParametersResult
from .runner import run_node
from .select import ENV_VAR, choose_backend, create_transport

__all__ = ['BEST_EFFORT', 'KEEP_ALL', 'KEEP_LAST', 'RELIABLE', 'TRANSIENT_LOCAL', 'VOLATILE', 'NodeLogger',
           'Publisher', 'QoS', 'ReceivedInfo', 'Service', 'Subscription', 'Timer', 'TopicInfo', 'Transport',
           'SetParametersResult', 'run_node', 'ENV_VAR', 'choose_backend', 'create_transport']
