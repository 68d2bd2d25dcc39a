"""
Recording topics into a rosbag2 directory (MCAP storage), and recovering a killed recording.

:class:`BagRecorder` writes the MCAP file with the ``mcap`` library's ``Writer`` (public API
only) in rosbag2's conventions (those of ``rosbag2_storage_mcap``): profile ``ros2``; one schema
per message type, encoding ``ros2msg``, holding the type's full message definition; one
channel per topic with message encoding ``cdr`` and ``offered_qos_profiles`` metadata; log and
publish time = the sample's sim-time stamp; and, on close, the ``rosbag2`` metadata record and
the bag directory's ``metadata.yaml`` (rosbag2 format 9).  The message definitions, type
hashes and the CDR serialization of the messages the monitor builds itself come from the
``rosbags`` type store.  rosbags' reader, the ``mcap`` library's reader, ``ros2 bag``,
Foxglove and PlotJuggler open the result as it is.

A killed recorder leaves an MCAP file with no summary and no ``metadata.yaml``.  What it loses
is bounded by :meth:`BagRecorder.flush` (``mcap.writer.Writer.flush``: the chunk in progress is
closed and written, and the file flushed): a SIGKILL loses exactly the messages written after
the last flush and keeps every one before it (the operating system keeps what was written;
only a power loss before the page cache reaches the disk could lose more).  The monitor
flushes every progress period (3 s wall), so a killed monitor loses at most its last 3 s of
messages.  :func:`recover` (``mas-sync bag-recover``) reads the unfinished file with the
``mcap`` library and writes a complete bag of every message that reached the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Dict, List, Optional, Tuple

import numpy as np
import yaml

from ..core.files import replace_text

#: rosbag2 metadata version written (Jazzy reads 9).
BAG_VERSION = 9
#: Uncompressed bytes after which a chunk is closed even between flushes (rosbag2: 768 KiB).
CHUNK_BYTES = 768 * 1024
#: ``ros_distro`` in metadata.yaml.
ROS_DISTRO = 'jazzy'
#: The recorder's name in the MCAP header (``library``).
LIBRARY = 'mas_sync_ros'


class BagRecorder:
    """
    Writes messages, serialized as CDR, stamped with sim time, into the bag ``path``.

    The bag is ``path/<name>_0.mcap`` plus ``path/metadata.yaml``, written by :meth:`close`.
    After a SIGKILL the file holds every message written before the last :meth:`flush`;
    :func:`recover` makes a complete bag of it.

    Parameters
    ----------
    path : pathlib.Path
        The bag directory; it must not exist.
    chunk_bytes : int
        Uncompressed chunk size [bytes] beyond which a chunk is closed without a flush.

    Raises
    ------
    FileExistsError
        If ``path`` exists.
    ImportError
        If the ``mcap`` or the ``rosbags`` library is not installed.

    """

    def __init__(self, path: Path, chunk_bytes: int = CHUNK_BYTES) -> None:
        from mcap.writer import CompressionType, Writer
        from rosbags.typesys import get_typestore, Stores
        if not hasattr(Writer, 'flush'):
            raise ImportError('the bag needs mcap >= 1.6 (Writer.flush)')
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self.path = Path(path)
        self.path.mkdir(parents=True)  # FileExistsError if it exists: never overwrite
        self.file = self.path / f'{self.path.name}_0.mcap'
        self._fh = open(self.file, 'xb')
        self._writer = Writer(self._fh, chunk_size=chunk_bytes,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._fh.flush()  # the header is on file from the start
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, Tuple[int, str]] = {}
        self._stamps: List[int] = []  # [first, last] log time [ns]
        self.counts: Dict[str, int] = {}
        self.flushed = 0
        self.closed = False

    def _channel(self, topic: str, msgtype: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msgtype:
                raise ValueError(f'{topic}: {msgtype} recorded as {known[1]} before')
            return known[0]
        schema = self._schemas.get(msgtype)
        if schema is None:
            if msgtype not in self._typestore.types:
                raise ValueError(f'message type {msgtype!r} of {topic} is unknown')
            msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
            schema = self._writer.register_schema(msgtype, 'ros2msg', msgdef.encode())
            self._schemas[msgtype] = schema
        channel = self._writer.register_channel(
            topic, 'cdr', schema, metadata={'offered_qos_profiles': '[]'})
        self._channels[topic] = (channel, msgtype)
        self.counts[topic] = 0
        return channel

    def write(self, topic: str, msgtype: str, msg: object, stamp_ns: int) -> None:
        """Record one message of ROS type ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``)."""
        data = self._typestore.serialize_cdr(self._convert(msg, msgtype), msgtype)
        self.write_raw(topic, msgtype, bytes(data), stamp_ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        """Record one message already serialized as CDR (as a raw subscription takes it)."""
        channel = self._channel(topic, msgtype)
        stamp = int(stamp_ns)
        self._writer.add_message(channel, log_time=stamp, data=data, publish_time=stamp)
        self.counts[topic] += 1
        if self._stamps:
            self._stamps[0] = min(self._stamps[0], stamp)
            self._stamps[1] = max(self._stamps[1], stamp)
        else:
            self._stamps = [stamp, stamp]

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

    def flush(self) -> int:
        """
        Close the chunk in progress and write it to the file; return the messages on file.

        A SIGKILL after this returns keeps every message written so far.
        """
        self._writer.flush()
        self.flushed = sum(self.counts.values())
        return self.flushed

    def metadata(self) -> dict:
        """Return the rosbag2 ``metadata.yaml`` content (``rosbag2_bagfile_information``)."""
        first, last = self._stamps if self._stamps else (0, 0)
        count = sum(self.counts.values())
        return {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.file.name],
            'duration': {'nanoseconds': last - first},
            'starting_time': {'nanoseconds_since_epoch': first},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': topic, 'type': msgtype, 'serialization_format': 'cdr',
                    'offered_qos_profiles': [],
                    'type_description_hash': self._typestore.hash_rihs01(msgtype)},
                 'message_count': self.counts[topic]}
                for topic, (_, msgtype) in self._channels.items()],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': self.file.name,
                       'starting_time': {'nanoseconds_since_epoch': first},
                       'duration': {'nanoseconds': last - first},
                       'message_count': count}],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and write ``metadata.yaml``."""
        if self.closed:
            return
        info = self.metadata()
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': yaml.safe_dump(info, sort_keys=False)})
        self._writer.finish()
        self._fh.close()
        replace_text(self.path / 'metadata.yaml',
                     yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
        self.closed = True


def open_recorder(path: Path) -> Optional[BagRecorder]:
    """Return a recorder, or None when the ``mcap`` or ``rosbags`` library is missing."""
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
        except Exception:  # noqa: BLE001 - any damage (a record, a chunk's compression):
            pass  # the file ends there for recovery; what came before it is complete
    return channels, messages


def recover(bag_dir: Path, out_dir: Path) -> Dict[str, int]:
    """
    Rebuild a complete bag in ``out_dir`` from the unfinished MCAP file(s) in ``bag_dir``.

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
    if not Path(bag_dir).is_dir():
        raise ValueError(f'{bag_dir}: not a bag directory')
    files = sorted(p for p in Path(bag_dir).glob('*.mcap') if p.is_file())
    if not files:
        raise ValueError(f'{bag_dir}: no .mcap file')
    if Path(out_dir).exists():
        raise FileExistsError(f'{out_dir} exists already')
    from rosbags.typesys import get_typestore, Stores
    known = get_typestore(Stores.ROS2_JAZZY).types
    read = [(path, read_unfinished_mcap(path)) for path in files]
    if not any(messages for _, (_, messages) in read):
        raise ValueError(f'{bag_dir}: nothing could be recovered (no complete message in '
                         f'{", ".join(p.name for p in files)})')
    for path, (channels, _) in read:
        for topic, msgtype in channels.values():
            if msgtype not in known:
                raise ValueError(f'{path}: message type {msgtype!r} of {topic} is unknown')
    out = BagRecorder(Path(out_dir))
    try:
        for _, (channels, messages) in read:
            for cid, stamp, data in messages:
                out.write_raw(*channels[cid], data, stamp)
    finally:
        out.close()
    return dict(out.counts)
