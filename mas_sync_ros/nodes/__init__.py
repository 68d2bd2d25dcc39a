"""
The rclpy nodes.  Importing this package refuses a middleware other than Fast DDS.

Every node module imports rclpy, and loading rcl under a middleware that is not installed
ends the process before any code of the node runs (status 102, no clear message); under one
that is installed the node would run without the loopback-only Fast DDS profile.  So the
check reads the environment here, before any node module (and rclpy) is imported: a node
started with another ``RMW_IMPLEMENTATION`` prints one FATAL line and exits with status 2.
"""

import os
import sys

from ..core.codes import NODE_ENVIRONMENT, NODE_EXIT_CONFIG
from ..ros.dds import middleware_error

# What the spawner gives its nodes, for a node started by hand (``ros2 run``) too: set
# before any node module imports numpy, after which OpenBLAS has read it.
for _KEY, _VALUE in NODE_ENVIRONMENT.items():
    os.environ.setdefault(_KEY, _VALUE)

_REFUSED = middleware_error()
if _REFUSED is not None:
    _NAME = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'mas_sync_ros'
    print(f'[FATAL] [{_NAME}]: {_REFUSED}', file=sys.stderr, flush=True)
    raise SystemExit(NODE_EXIT_CONFIG)
