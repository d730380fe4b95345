"""Writing a new rosbag2 directory with ``rosbags``: :class:`BagWriter`, QoS profiles."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
import os
from pathlib import Path
from typing import Any

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from .errors import BagError
from .messages import serialize, topic_name, TYPESTORE

__all__ = ['BagWriter', 'QOS_PROFILES']


_ZERO = QosTime(0, 0)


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
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        """Open the bag and add the topics."""
        self._writer.open()
        for entry in self._topics:
            topic, msgtype = entry[0], entry[1]
            qos = QOS_PROFILES[entry[2]] if len(entry) > 2 else QOS_PROFILES['reliable']
            name = topic_name(topic)
            self._connections[name] = self._writer.add_connection(
                name, msgtype, typestore=TYPESTORE, offered_qos_profiles=[qos])
            self.counts[name] = 0
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        """
        Finish the bag, also after an error in the ``with`` block.

        What was written before the error stays a readable bag (footer, summary and
        ``metadata.yaml``): a replay that fails midway keeps its estimates up to there.
        Only when finishing fails too is the bag abandoned as it is.
        """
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
        self._writer.write(connection, int(stamp_ns), data)
        self.counts[name] += 1
