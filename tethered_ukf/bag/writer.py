"""
Writing a new rosbag2 directory with ``rosbags``: :class:`BagWriter`, QoS profiles.

``rosbags`` writes the directory: the MCAP header, schemas, channels, chunks, summary and
``metadata.yaml``. Only a message's own record is appended here (:class:`_McapAppender`),
for an MCAP bag written by the ``rosbags`` version this was checked against: the same
bytes at the same place as ``rosbags``' ``Writer.write`` (with its ``McapWriter.write``),
2.5 µs a message against 9 µs (a 724-byte Odometry; a 50 s replay writes 45 000).
``test/test_bag_fast_io.py`` checks that both write the same files, byte for byte.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from importlib.metadata import version
import os
from pathlib import Path
import struct
from typing import Any

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter

from .errors import BagError
from .messages import jazzy_typestore, serialize, topic_name

__all__ = ['BagWriter', 'QOS_PROFILES']


_ZERO = QosTime(0, 0)
#: The ``rosbags`` versions whose MCAP writer :class:`_McapAppender` reproduces.
_APPENDER_VERSIONS = ('0.11.',)
#: An MCAP Message record's opcode, length and fields before its data: channel id,
#: sequence (0, as rosbags writes it), log time, publish time (the log time again).
_MESSAGE = struct.Struct('<BQHIQQ')
#: rosbags closes a chunk once its uncompressed records pass 1 MiB.
_CHUNK_BYTES = 2 ** 20


def _qos(reliable: bool, transient_local: bool = False, depth: int = 10) -> Qos:
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _ZERO, _ZERO, QosLiveliness.AUTOMATIC, _ZERO, False)


#: Offered QoS recorded with a topic: what ``ros2 bag play`` will publish with.
QOS_PROFILES = {
    'sensor': _qos(reliable=False, depth=5),     # rclpy's qos_profile_sensor_data
    'reliable': _qos(reliable=True),
    'latched': _qos(reliable=True, transient_local=True, depth=1),
}


class _McapAppender:
    """
    ``rosbags``' ``Writer.write`` and ``McapWriter.write`` of one MCAP message, inlined.

    The record goes into ``rosbags``' pending chunk, where and as ``rosbags`` puts it, with
    the chunk's message index entry and time span, and ``rosbags`` closes the chunk past
    1 MiB as it does; the counts and the bag's time span, which ``rosbags`` writes into the
    summary and ``metadata.yaml`` on closing, are kept here and handed over by
    :meth:`flush`. What ``rosbags`` does on writing and this does not: check that the
    connection was added (:class:`BagWriter` has), and compress a message on its own
    (sqlite3 only).
    """

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._storage: McapWriter = writer.storage
        self._counts: dict[int, int] = {}
        self._first_ns = 2 ** 63 - 1
        self._last_ns = 0

    @staticmethod
    def applies(writer: Writer) -> bool:
        """Whether ``writer`` is an open ``rosbags`` MCAP writer of a version reproduced."""
        return (type(writer.storage) is McapWriter
                and writer.compression_mode in (CompressionMode.NONE, CompressionMode.STORAGE)
                and version('rosbags').startswith(_APPENDER_VERSIONS))

    def write(self, connection_id: int, log_ns: int, data: bytes | bytearray | memoryview
              ) -> None:
        """Append one message record to the pending chunk."""
        self.write_many(((connection_id, log_ns, data),))

    def write_many(self, entries: Iterable[tuple[int, int, bytes]]) -> None:
        """Append ``(connection id, log time, data)`` records, each as :meth:`write` does."""
        storage = self._storage
        counts = self._counts
        pack = _MESSAGE.pack
        chunk = storage.chunk
        bio, msgs = chunk.bio, chunk.msgs
        for connection_id, log_ns, data in entries:
            if log_ns < chunk.message_start_time:
                chunk.message_start_time = log_ns
            if log_ns > chunk.message_end_time:
                chunk.message_end_time = log_ns
            msgs[connection_id].append((log_ns, bio.tell()))
            size = data.nbytes if isinstance(data, memoryview) else len(data)
            bio.write(pack(0x05, 22 + size, connection_id, 0, log_ns, log_ns))
            bio.write(data)
            counts[connection_id] = counts.get(connection_id, 0) + 1
            if log_ns < self._first_ns:
                self._first_ns = log_ns
            if log_ns > self._last_ns:
                self._last_ns = log_ns
            if bio.tell() > _CHUNK_BYTES:
                storage.close_chunk()
                chunk = storage.chunk       # a new pending chunk
                bio, msgs = chunk.bio, chunk.msgs

    def flush(self) -> None:
        """Hand the counts and the time span to ``rosbags``, which writes them on closing."""
        storage, writer = self._storage, self._writer
        for cid, n in self._counts.items():
            storage.channel_stats[cid] += n
            writer.counts[cid] += n
        self._counts.clear()
        storage.message_start_time = min(storage.message_start_time, self._first_ns)
        storage.message_end_time = max(storage.message_end_time, self._last_ns)
        writer.min_timestamp = min(writer.min_timestamp, self._first_ns)
        writer.max_timestamp = max(writer.max_timestamp, self._last_ns)


class BagWriter:
    """
    Write a new rosbag2 directory with ``rosbags``.

    Parameters
    ----------
    path
        The bag directory to create (it must not exist).
    topics
        ``(topic, msgtype)`` or ``(topic, msgtype, qos)`` with ``qos`` a key of
        :data:`QOS_PROFILES`; topics are stored fully qualified.
    storage
        ``mcap`` (default) or ``sqlite3``.
    compress
        zstd compression: of each MCAP chunk (storage-level, readable by every MCAP
        reader), or of each message for sqlite3.
    custom_data
        String key -> string value, stored in ``metadata.yaml``.

    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[Sequence[str]],
                 storage: str = 'mcap', compress: bool = True,
                 custom_data: Mapping[str, str] | None = None) -> None:
        plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f'unknown storage {storage!r}; use mcap or sqlite3')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; not overwriting it')
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=plugins[storage])
        if compress:
            mode = CompressionMode.STORAGE if storage == 'mcap' else CompressionMode.MESSAGE
            self._writer.set_compression(mode, CompressionFormat.ZSTD)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._topics = [tuple(t) for t in topics]
        self._connections: dict[str, Any] = {}
        self._ids: dict[str, int] = {}
        self._appender: _McapAppender | None = None
        #: topic as given -> (stored name, connection id), for write_many
        self._resolved: dict[str, tuple[str, int]] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        """Open the bag and add the topics."""
        self._writer.open()
        for entry in self._topics:
            topic, msgtype = entry[0], entry[1]
            qos = QOS_PROFILES[entry[2]] if len(entry) > 2 else QOS_PROFILES['reliable']
            name = topic_name(topic)
            self._connections[name] = self._writer.add_connection(
                name, msgtype, typestore=jazzy_typestore(), offered_qos_profiles=[qos])
            self._ids[name] = self._connections[name].id
            self.counts[name] = 0
        if _McapAppender.applies(self._writer):
            self._appender = _McapAppender(self._writer)
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        """
        Finish the bag, also after an error in the ``with`` block.

        What was written before the error stays a readable bag (footer, summary and
        ``metadata.yaml``): a replay that fails midway keeps its estimates up to there.
        Only when finishing fails too is the bag abandoned as it is.
        """
        if self._appender is not None:
            self._appender.flush()
        if exc_type is None:
            self._writer.close()
            return
        try:
            self._writer.close()
        except Exception:  # noqa: B902  the first error is the one to report
            self._writer.abort()

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """
        Write one message.

        Parameters
        ----------
        topic
            A topic given to the constructor.
        stamp_ns
            Log time, ns (the simulator uses the header stamp).
        msg
            A :data:`TYPESTORE` message (or its CDR bytes).

        """
        name = topic_name(topic)
        try:
            connection = self._connections[name]
        except KeyError:
            raise BagError(f'topic {name!r} was not declared to the writer') from None
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else serialize(msg)
        if self._appender is not None:
            self._appender.write(self._ids[name], int(stamp_ns), data)
        else:
            self._writer.write(connection, int(stamp_ns), data)
        self.counts[name] += 1

    def write_many(self, entries: Iterable[tuple[str, int, Any]]) -> None:
        """
        Write ``(topic, stamp_ns, msg)`` messages in order, as :meth:`write` writes each.

        One call for the replay's eight or so messages of an estimate: each topic's name
        and id looked up once per writer, the records appended in one loop.
        """
        if self._appender is None:
            for topic, stamp_ns, msg in entries:
                self.write(topic, stamp_ns, msg)
            return
        resolved = self._resolved
        names, records = [], []
        # all resolved and serialised first: an undeclared topic writes none of them
        for topic, stamp_ns, msg in entries:
            known = resolved.get(topic)
            if known is None:
                name = topic_name(topic)
                if name not in self._ids:
                    raise BagError(f'topic {name!r} was not declared to the writer')
                known = resolved[topic] = (name, self._ids[name])
            data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else serialize(msg)
            names.append(known[0])
            records.append((known[1], int(stamp_ns), data))
        self._appender.write_many(records)
        counts = self.counts
        for name in names:
            counts[name] += 1
