"""
The run's Fast DDS discovery server: one participant that every other process discovers through.

Started by the spawner with ``spawn --discovery server`` in the environment of
:func:`mas_sync_ros.ros.dds.server_environment`, whose default profile makes this process's one
participant a ``SERVER`` at ``interface:port`` (:func:`mas_sync_ros.ros.dds.server_profile_xml`);
every other process of the run is its client.  An rclpy node creates the participant (rmw
makes one per context, at the first node); it has no parameters, timers or subscriptions,
no rosout and no parameter services: it only has to exist.  It ends on SIGINT / SIGTERM.
"""

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .lifecycle import spin_nodes, StopRequest

NODE_NAME = 'discovery_server'


def main(args=None) -> None:
    """Create the server's participant and keep it until a stop signal."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    node = None
    try:
        node = Node(NODE_NAME, namespace='/mas_sync_ros', enable_rosout=False,
                    start_parameter_services=False)
        node.get_logger().info('discovery server up')
        spin_nodes([node], stop)
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        stop.restore()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
