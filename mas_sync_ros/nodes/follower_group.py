"""
Several followers in one process, one node each, for runs larger than one process per agent.

``--ros-args -p first_agent:=1 -p last_agent:=10 -p scenario:=...``: every ``-p`` parameter
is given to each follower (``agent_id`` and the namespace are set per follower).  The nodes
are exactly the :class:`Follower` nodes of the one-agent executable, spun by one executor
(:func:`~mas_sync_ros.nodes.common.make_executor`).
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .common import (config_error_message, CONFIG_ERRORS, describe, executor_kind,
                     EXIT_CONFIG, MAX_AGENT_ID, spin_nodes, StopRequest)
from .follower import Follower
from ..core.errors import ScenarioError
from ..ros.interfaces import agent_namespace


def main(args=None) -> None:
    """Run followers ``first_agent..last_agent`` in this process."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    host = None
    nodes = []
    try:
        executor_kind()
        host = Node('follower_group')
        host.declare_parameter('first_agent', 1, describe('first agent id hosted here',
                                                          int_range=(1, MAX_AGENT_ID)))
        host.declare_parameter('last_agent', 1, describe('last agent id hosted here',
                                                         int_range=(1, MAX_AGENT_ID)))
        first = host.get_parameter('first_agent').value
        last = host.get_parameter('last_agent').value
        if last < first:
            raise ScenarioError(f'last_agent: {last} is below first_agent {first}')
        for agent_id in range(first, last + 1):
            nodes.append(Follower(namespace=agent_namespace(agent_id),
                                  parameter_overrides=[Parameter('agent_id', value=agent_id)]))
        host.get_logger().info(f'hosting agents {first}..{last}')
        spin_nodes([host] + nodes, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CONFIG_ERRORS as exc:
        rclpy.logging.get_logger('follower_group').fatal(config_error_message(exc))
        raise SystemExit(EXIT_CONFIG)
    finally:
        for node in nodes:
            node.on_exit()
            node.destroy_node()
        if host is not None:
            host.destroy_node()
        stop.restore()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
