"""
Recording topics into a rosbag2 directory (MCAP storage) with the ``rosbags`` library.

A recorder finalizes its bag (MCAP summary and ``metadata.yaml``) only when it is closed.  A
monitor that is killed leaves an unfinished MCAP file: :meth:`BagRecorder.flush`, called every
few seconds, writes out what is buffered, and :func:`recover` turns the unfinished file into a
complete bag with every message that reached the file (``mas-sync bag-recover``): the ``mcap``
library reads the unfinished file, rosbags writes the new bag.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Dict, List, Optional, Tuple

import numpy as np

#: rosbag2 metadata version written (Jazzy reads 9).
BAG_VERSION = 9


class BagRecorder:
    """
    Writes received messages, serialized as CDR, stamped with sim time, into ``path``.

    ``ros2 bag info``, Foxglove and PlotJuggler open the result as it is.  ``metadata.yaml``
    is written by :meth:`close`; after a SIGKILL, :func:`recover` rebuilds the bag from what
    :meth:`flush` had written.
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

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        """Record one message already serialized as CDR (as a raw subscription takes it)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
            self._connections[topic] = conn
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

    def flush(self) -> bool:
        """
        Write the messages buffered so far to the file (as one MCAP chunk); return success.

        rosbags keeps up to 1 MiB of messages in memory before it writes a chunk; a kill
        would lose them.  rosbags (0.11) has no public way to write a chunk early: its MCAP
        writer's chunk size is fixed at 1 MiB and ``Writer`` has no flush.  So this reaches
        into that writer (``storage.close_chunk``, ``storage.bio``), checks that it has what
        it needs and otherwise does nothing (returns False: the bag is still finalized at
        close, a kill loses more).  Writing the MCAP file with the ``mcap`` library's
        ``Writer`` (public ``chunk_size``) would mean writing rosbag2's metadata ourselves.
        """
        storage = getattr(self._writer, 'storage', None)
        chunk = getattr(storage, 'chunk', None)
        if storage is None or not hasattr(storage, 'close_chunk') or chunk is None or \
                not hasattr(storage, 'bio'):
            return False
        if getattr(chunk, 'msgs', None):
            storage.close_chunk()
        storage.bio.flush()
        return True

    def close(self) -> None:
        """Finish the bag (writes metadata.yaml)."""
        self._writer.close()


def open_recorder(path: Path) -> Optional[BagRecorder]:
    """Return a recorder, or None when the ``rosbags`` library is not installed."""
    try:
        return BagRecorder(path)
    except ImportError:
        return None


def read_unfinished_mcap(path: Path) -> Tuple[Dict[int, Tuple[str, str]],
                                              List[Tuple[int, int, bytes]]]:
    """
    Read the channels and messages of an MCAP file that was never finished.

    Returns ``({channel id: (topic, message type)}, [(channel id, log time [ns], CDR)])``,
    in file order.  The ``mcap`` library reads the records linearly (no summary needed,
    chunks of any compression it supports); a record the kill cut short ends the file.

    Raises
    ------
    ValueError
        If the file is not an MCAP file.
    ImportError
        If the ``mcap`` library is not installed.

    """
    from mcap.exceptions import EndOfFile, InvalidMagic
    from mcap.reader import NonSeekingReader

    class WholeReads:
        """The file, read as mcap reads it; a short read (the cut) is its end of file."""

        def __init__(self, stream: BinaryIO) -> None:
            self._stream = stream

        def read(self, size: int = -1) -> bytes:
            data = self._stream.read(size)
            if size is not None and 0 <= size != len(data):
                # mcap raises EndOfFile only when nothing is left; a record cut short would
                # otherwise be parsed from fewer bytes than its length says.
                raise EndOfFile()
            return data

    channels: Dict[int, Tuple[str, str]] = {}
    messages: List[Tuple[int, int, bytes]] = []
    with open(path, 'rb') as stream:
        try:
            reader = NonSeekingReader(WholeReads(stream), validate_crcs=True)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                channels.setdefault(channel.id, (channel.topic, schema.name if schema else ''))
                messages.append((channel.id, message.log_time, message.data))
        except InvalidMagic:
            raise ValueError(f'{path}: not an MCAP file') from None
        except EndOfFile:  # the unfinished end: everything before it is complete
            pass
    return channels, messages


def recover(bag_dir: Path, out_dir: Path) -> Dict[str, int]:
    """
    Rebuild a complete bag in ``out_dir`` from the unfinished MCAP file in ``bag_dir``.

    Returns the number of messages recovered per topic.

    Raises
    ------
    ValueError
        If ``bag_dir`` holds no MCAP file, or one with a message type rosbags does not know.
    FileExistsError
        If ``out_dir`` exists.
    ImportError
        If the ``rosbags`` or the ``mcap`` library is not installed.

    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    files = sorted(Path(bag_dir).glob('*.mcap'))
    if not files:
        raise ValueError(f'{bag_dir}: no .mcap file')
    if Path(out_dir).exists():
        raise FileExistsError(f'{out_dir} exists already')
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: Dict[str, int] = {}
    with Writer(Path(out_dir), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as out:
        conns = {}
        for path in files:
            channels, messages = read_unfinished_mcap(path)
            for cid, (topic, msgtype) in channels.items():
                if msgtype not in typestore.types:
                    raise ValueError(f'{path}: message type {msgtype!r} of {topic} is unknown')
                if topic not in conns:
                    conns[topic] = out.add_connection(topic, msgtype, typestore=typestore)
            for cid, stamp, data in messages:
                topic = channels[cid][0]
                out.write(conns[topic], stamp, data)
                counts[topic] = counts.get(topic, 0) + 1
    return counts
