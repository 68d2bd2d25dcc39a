"""Recording topics into a rosbag2 directory (MCAP storage) with the ``rosbags`` library."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional

import numpy as np

#: rosbag2 metadata version written (Jazzy reads 9).
BAG_VERSION = 9


class BagRecorder:
    """
    Writes received messages, serialized as CDR, stamped with sim time, into ``path``.

    ``ros2 bag info``, Foxglove and PlotJuggler open the result as it is.  ``metadata.yaml``
    is written by :meth:`close`; a run that is killed (SIGKILL) keeps the MCAP file, which
    ``ros2 bag reindex`` can recover.
    """

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}

    def write(self, topic: str, msgtype: str, msg: object, stamp_ns: int) -> None:
        """Record one message of ROS type ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
            self._connections[topic] = conn
        data = self._typestore.serialize_cdr(self._convert(msg, msgtype), msgtype)
        self._writer.write(conn, int(stamp_ns), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _convert(self, msg: object, msgtype: str) -> object:
        """Return the rosbags twin of an rclpy message (the types this project records)."""
        types = self._typestore.types
        if msgtype == 'std_msgs/msg/UInt32':
            return types[msgtype](data=int(msg.data))
        if msgtype != 'sensor_msgs/msg/JointState':
            raise ValueError(f'no bag conversion for {msgtype}')
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=msg.header.stamp.sec,
                                                       nanosec=msg.header.stamp.nanosec),
            frame_id=msg.header.frame_id)
        return types[msgtype](header=header, name=list(msg.name),
                              position=np.asarray(msg.position, dtype=np.float64),
                              velocity=np.asarray(msg.velocity, dtype=np.float64),
                              effort=np.asarray(msg.effort, dtype=np.float64))

    def close(self) -> None:
        """Finish the bag (writes metadata.yaml)."""
        self._writer.close()


def open_recorder(path: Path) -> Optional[BagRecorder]:
    """Return a recorder, or None when the ``rosbags`` library is not installed."""
    try:
        return BagRecorder(path)
    except ImportError:
        return None
