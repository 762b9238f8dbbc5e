"""What the ROS 2 launch files (``launch/*.launch.py``) share: this package's parameter files in
its installed share directory, and a node action for one of its executables.

launch_ros and ament_index_python exist only where ROS 2 is sourced, so they are imported inside
the functions: this module imports anywhere, and test_graph_launch runs the launch files against
stand-ins of those modules.
"""

import os
from typing import Any, Optional, Sequence

from . import PACKAGE_NAME


def share_config(name: str) -> str:
    """Path of ``config/<name>`` in this package's installed share directory (ament index)."""
    from ament_index_python.packages import get_package_share_directory  # ROS 2 only: see the module docstring
    return os.path.join(get_package_share_directory(PACKAGE_NAME), 'config', name)


def package_node(executable: str, parameters: Optional[Sequence[Any]] = None, **kwargs: Any) -> Any:
    """A ``launch_ros.actions.Node`` running this package's ``executable`` under the same node name
    (the key of its section in config/*.yaml), logging to the screen; ``kwargs`` go to Node."""
    from launch_ros.actions import Node  # ROS 2 only: see the module docstring
    if parameters is not None:
        kwargs['parameters'] = list(parameters)
    return Node(package=PACKAGE_NAME, executable=executable, name=executable, output='screen', **kwargs)
