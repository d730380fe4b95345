"""Reading a rosbag2 directory (MCAP or sqlite3) with ``rosbags``: :class:`BagReader`."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
import os
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos
import yaml

from .arrays import _stack, TopicArrays
from .errors import BagError
from .messages import topic_name, TYPESTORE
from .records import _CONVERTERS, Record

__all__ = ['BagReader']


class BagReader:
    """
    A rosbag2 directory (MCAP or sqlite3), read with ``rosbags``.

    Use as a context manager::

        with BagReader('bags/experiment1_seed1') as bag:
            bag.require({'imu/data': IMU})
            for topic, log_time_ns, record in bag.records(['imu/data', 'altimeter']):
                ...
            imu = bag.arrays('imu/data', IMU)

    Topic names may be given with or without the leading slash.

    Parameters
    ----------
    path
        The bag directory.

    Raises
    ------
    BagError
        Not a readable bag.

    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'no bag at {self.path}')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'{self.path} is not a rosbag2 directory (no metadata.yaml)')
        try:
            self._reader = AnyReader([self.path], default_typestore=TYPESTORE)
            self._reader.open()
        except Exception as exc:  # noqa: B902  rosbags raises many types; name the bag
            raise BagError(f'cannot open bag {self.path}: {exc}') from exc
        self._connections = {}
        for c in self._reader.connections:
            self._connections.setdefault(topic_name(c.topic), []).append(c)

    def __enter__(self) -> BagReader:
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Close the bag."""
        self.close()

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic (fully qualified) -> message type."""
        return {t: cs[0].msgtype for t, cs in self._connections.items()}

    def message_count(self, topic: str) -> int:
        """Count the messages on a topic (0 if absent)."""
        return sum(c.msgcount for c in self._connections.get(topic_name(topic), ()))

    @property
    def start_ns(self) -> int:
        """Log time of the first message, ns."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Log time of the last message, ns (rosbags' end time is exclusive)."""
        return int(self._reader.end_time) - 1

    @property
    def custom_data(self) -> dict[str, str]:
        """Return ``custom_data`` of ``metadata.yaml`` (empty if none, or not rosbag2)."""
        try:
            with open(self.path / 'metadata.yaml', encoding='utf-8') as stream:
                info = yaml.safe_load(stream)['rosbag2_bagfile_information']
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            return {}
        return dict(info.get('custom_data') or {})

    def require(self, expected: Mapping[str, str] | Iterable[str]) -> None:
        """
        Check that topics exist, and have the given types.

        Parameters
        ----------
        expected
            Topic -> message type, or just topics.

        Raises
        ------
        BagError
            A topic is missing or has another type; the message lists what the bag has.

        """
        wanted = (dict(expected) if isinstance(expected, Mapping)
                  else dict.fromkeys(expected))
        have = self.topics
        for topic, msgtype in wanted.items():
            name = topic_name(topic)
            if name not in have:
                listing = ', '.join(f'{t} ({m})' for t, m in sorted(have.items()))
                raise BagError(f'bag {self.path} has no topic {name!r}; it has: '
                               f'{listing or "no topics"}')
            if msgtype is not None and have[name] != msgtype:
                raise BagError(f'topic {name!r} in bag {self.path} has type {have[name]}, '
                               f'expected {msgtype}')
            if have[name] not in _CONVERTERS:
                raise BagError(f'topic {name!r} in bag {self.path} has type {have[name]}, '
                               f'which tethered_ukf.bag does not convert')

    def records(self, topics: Mapping[str, str] | Iterable[str] | None = None
                ) -> Iterator[tuple[str, int, Record]]:
        """
        Typed records of some topics, in log-time order.

        Parameters
        ----------
        topics
            Topic -> expected type, or topics, or None for every topic of a supported type.
            Each is checked first (:meth:`require`).

        Yields
        ------
        tuple
            ``(topic, log_time_ns, record)`` with the topic fully qualified.

        """
        if topics is None:
            names = [t for t, m in self.topics.items() if m in _CONVERTERS]
        else:
            self.require(topics)
            names = [topic_name(t) for t in topics]
        connections = [c for t in names for c in self._connections[t]]
        for connection, log_time, raw in self._reader.messages(connections=connections):
            msg = self._reader.deserialize(raw, connection.msgtype)
            yield topic_name(connection.topic), int(log_time), _CONVERTERS[connection.msgtype](msg)

    def raw_messages(self, topics: Mapping[str, str] | Iterable[str] | None = None, *,
                     start_ns: int | None = None, stop_ns: int | None = None
                     ) -> Iterator[tuple[str, int, str, bytes]]:
        """
        Yield the serialised messages of some topics in log-time order, undeserialised.

        Unlike :meth:`records` this takes topics of any type (a bag player or a copy needs
        no converter), so only presence and, when given, the type are checked.

        Parameters
        ----------
        topics
            Topic -> expected type, or topics, or None for every topic.
        start_ns, stop_ns
            Only messages logged in ``[start_ns, stop_ns)``; None: from the start / to the end.

        Yields
        ------
        tuple
            ``(topic, log_time_ns, msgtype, data)`` with the topic fully qualified and
            ``data`` the CDR bytes as stored.

        Raises
        ------
        BagError
            A topic is missing or has another type than the one given.

        """
        have = self.topics
        if topics is None:
            names = list(have)
        else:
            wanted = dict(topics) if isinstance(topics, Mapping) else dict.fromkeys(topics)
            names = []
            for topic, msgtype in wanted.items():
                name = topic_name(topic)
                if name not in have:
                    listing = ', '.join(f'{t} ({m})' for t, m in sorted(have.items()))
                    raise BagError(f'bag {self.path} has no topic {name!r}; it has: '
                                   f'{listing or "no topics"}')
                if msgtype is not None and have[name] != msgtype:
                    raise BagError(f'topic {name!r} in bag {self.path} has type '
                                   f'{have[name]}, expected {msgtype}')
                names.append(name)
        connections = [c for t in names for c in self._connections[t]]
        for connection, log_time, raw in self._reader.messages(
                connections=connections, start=start_ns, stop=stop_ns):
            yield topic_name(connection.topic), int(log_time), connection.msgtype, bytes(raw)

    def offered_qos(self, topic: str) -> list[Qos]:
        """
        Return the QoS profiles offered by a topic's recorded publishers (empty: unknown).

        Parameters
        ----------
        topic
            The topic.

        Returns
        -------
        list
            ``rosbags.interfaces.Qos`` profiles, as ``metadata.yaml`` stores them.

        """
        profiles: list[Qos] = []
        for connection in self._connections.get(topic_name(topic), ()):
            profiles += list(getattr(connection.ext, 'offered_qos_profiles', None) or ())
        return profiles

    def read(self, topic: str, msgtype: str | None = None) -> list[Record]:
        """
        Every record of one topic, in log-time order.

        Parameters
        ----------
        topic
            The topic.
        msgtype
            Its expected type (None: any supported type).

        Returns
        -------
        list
            The records.

        """
        return [r for _, _, r in self.records({topic: msgtype} if msgtype else [topic])]

    def arrays(self, topic: str, msgtype: str | None = None) -> TopicArrays:
        """
        Stack one topic into numpy arrays, as :class:`TopicArrays` describes.

        Parameters
        ----------
        topic
            The topic.
        msgtype
            Its expected type (None: any supported type).

        Returns
        -------
        TopicArrays
            The stacked messages.

        """
        self.require({topic: msgtype} if msgtype else [topic])
        name = topic_name(topic)
        logs, records = [], []
        for _, log_time, record in self.records([name]):
            logs.append(log_time)
            records.append(record)
        return _stack(name, self.topics[name], logs, records)
