"""
Reading a rosbag2 directory (MCAP or sqlite3) with ``rosbags``: :class:`BagReader`.

A damaged bag is read as far as it goes, never refused for one bad message: a message
that does not deserialise, or whose fields do not make a record, is skipped and counted
in :attr:`BagReader.problems`; an MCAP file that ``rosbags`` cannot open (cut short,
without its summary or footer) is read record by record (:mod:`.salvage`), and the
truncation is reported there too.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, Qos
import yaml

from .arrays import _concatenate, _stack, TopicArrays
from .cdr import decode_doubles, decode_record, DoublesBlock, same_definitions
from .chunks import IndexedMcap
from .errors import BagError, RecordError
from .messages import jazzy_typestore, topic_name
from .records import _CONVERTERS, Record, record_from_cdr
from .salvage import SalvagedMcap

__all__ = ['BagReader', 'ReadProblems']

#: libyaml's safe loader where PyYAML has it: a simulated bag's metadata.yaml (its
#: parameters in custom_data) takes 27 ms to parse in Python, 2 ms so.
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
#: Records per chunk of :meth:`BagReader.arrays`.
_ARRAYS_CHUNK = 4096


@dataclass
class ReadProblems:
    """
    What a :class:`BagReader` could not read, and read around.

    Attributes
    ----------
    skipped
        ``(topic, reason) -> messages`` skipped while reading records; reasons are
        ``undecodable`` (bad CDR) and the :class:`~tethered_ukf.bag.RecordError` reasons
        (``inconsistent joint state``, ``inconsistent message``).
    damage
        One line per damaged file (``x.mcap: truncated after N messages (...)``) or read
        error.
    first_errors
        ``(topic, reason) ->`` the error of the first such message.

    """

    skipped: dict[tuple[str, str], int] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)
    first_errors: dict[tuple[str, str], str] = field(default_factory=dict)

    def __bool__(self) -> bool:
        """Whether anything was skipped or damaged."""
        return bool(self.skipped or self.damage)

    @property
    def skipped_total(self) -> int:
        """Return the number of messages skipped."""
        return sum(self.skipped.values())

    def summary(self) -> str:
        """Return one line: the damage, then the skipped messages by topic and reason."""
        parts = list(self.damage)
        if self.skipped:
            n = self.skipped_total
            parts.append(f'skipped {n} message{"s" if n != 1 else ""}: ' + ', '.join(
                f'{t} {r} x{c}' for (t, r), c in sorted(self.skipped.items())))
        return '; '.join(parts) or 'no problems'

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready counts: ``skipped`` (``'topic: reason'`` -> n), its total, ``damage``."""
        return {'skipped': {f'{t}: {r}': c for (t, r), c in sorted(self.skipped.items())},
                'skipped_total': self.skipped_total, 'damage': list(self.damage)}


class BagReader:
    """
    A rosbag2 directory (MCAP or sqlite3), read with ``rosbags``.

    Use as a context manager::

        with BagReader('bags/experiment1_seed1') as bag:
            bag.require({'imu/data': IMU})
            for topic, log_time_ns, record in bag.records(['imu/data', 'altimeter']):
                ...
            imu = bag.arrays('imu/data', IMU)
            if bag.problems:
                print(bag.problems.summary())

    Topic names may be given with or without the leading slash. An MCAP bag that
    ``rosbags`` cannot open (a file cut short, a directory whose ``metadata.yaml`` is
    missing or lists a file without its footer) is read as far as its whole chunks go;
    :attr:`problems` says so, and counts the messages :meth:`records` skipped.

    Parameters
    ----------
    path
        The bag directory, or one ``.mcap`` file.

    Raises
    ------
    BagError
        Not a bag, or nothing in it is readable.

    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.problems = ReadProblems()
        # Each skipped message is counted once, however many times it is read.
        self._seen: set[tuple[str, str, int, int]] = set()
        if not self.path.exists():
            raise BagError(f'no bag at {self.path}')
        has_metadata = (self.path / 'metadata.yaml').is_file()
        mcaps = self._mcap_files(has_metadata)
        if self.path.is_dir() and not has_metadata and not mcaps:
            raise BagError(f'{self.path} is not a rosbag2 directory (no metadata.yaml)')
        try:
            if self.path.is_dir() and not has_metadata:
                raise BagError('no metadata.yaml')
            self._reader: AnyReader | SalvagedMcap = AnyReader(
                [self.path], default_typestore=jazzy_typestore())
            self._reader.open()
        except Exception as exc:  # noqa: B902  rosbags raises many types; name the bag
            if not mcaps:
                raise BagError(f'cannot open bag {self.path}: {exc}') from exc
            self._reader = self._salvage(mcaps, exc)
        self._connections: dict[str, list[Connection]] = {}
        for c in self._reader.connections:
            self._connections.setdefault(topic_name(c.topic), []).append(c)
        self._indexed: IndexedMcap | None = None
        self._channels: dict[int, Connection] = {}
        if isinstance(self._reader, AnyReader) and len(mcaps) == 1 and \
                self._listed_only(mcaps[0], has_metadata):
            self._open_indexed(mcaps[0])

    def _listed_only(self, mcap: Path, has_metadata: bool) -> bool:
        """Whether ``rosbags`` reads ``mcap`` and nothing else (a file, or the one listed)."""
        if self.path.is_file() or not has_metadata:
            return self.path.is_file()
        return self._listed == [mcap.name]

    def _open_indexed(self, mcap: Path) -> None:
        """Read the messages chunk by chunk where each channel is one connection."""
        try:
            indexed = IndexedMcap(mcap)
        except Exception:  # noqa: B902  no summary, or one mcap cannot parse: rosbags reads
            return
        channels = {}
        for cid, (topic, msgtype) in indexed.channels.items():
            matching = [c for c in self._connections.get(topic_name(topic), ())
                        if c.msgtype == msgtype]
            if len(matching) != 1:
                indexed.close()
                return
            channels[cid] = matching[0]
        self._indexed, self._channels = indexed, channels

    def _mcap_files(self, has_metadata: bool) -> list[Path]:
        """Return the bag's MCAP files that exist, in order (empty for sqlite3)."""
        #: The files metadata.yaml lists (empty: none, or no metadata.yaml).
        self._listed: list[str] = []
        if self.path.is_file():
            return [self.path] if self.path.suffix == '.mcap' else []
        if not self.path.is_dir():
            return []
        listed: list[str] = []
        if has_metadata:
            try:
                with open(self.path / 'metadata.yaml', encoding='utf-8') as stream:
                    info = yaml.load(stream, Loader=_YAML_LOADER)['rosbag2_bagfile_information']
                listed = [str(f) for f in info.get('relative_file_paths') or ()]
            except (OSError, KeyError, TypeError, AttributeError, yaml.YAMLError):
                listed = []
            self._listed = listed
        if not listed:
            listed = sorted(p.name for p in self.path.glob('*.mcap'))
        return [self.path / f for f in listed
                if f.endswith('.mcap') and (self.path / f).is_file()]

    def _salvage(self, files: list[Path], cause: Exception) -> SalvagedMcap:
        reader = SalvagedMcap(files)
        damage = [line for line in (f.describe() for f in reader.files) if line]
        if not sum(f.messages for f in reader.files):
            detail = '; '.join(damage) or 'no messages'
            raise BagError(f'cannot open bag {self.path}: {cause}; nothing readable in it '
                           f'({detail})') from cause
        # A whole file that rosbags still refused (e.g. a bad metadata.yaml): say why.
        self.problems.damage.extend(damage or [f'{self.path.name}: rosbags cannot open it '
                                               f'({cause}); read record by record'])
        return reader

    def __enter__(self) -> BagReader:
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Close the bag."""
        self.close()

    def close(self) -> None:
        """Close the bag."""
        if self._indexed is not None:
            self._indexed.close()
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
                info = yaml.load(stream, Loader=_YAML_LOADER)['rosbag2_bagfile_information']
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            return {}
        return dict(info.get('custom_data') or {})

    def _checked_topics(self, expected: Mapping[str, str] | Iterable[str]) -> list[str]:
        """Return the fully qualified names of ``expected``, checked to exist with its types."""
        wanted = dict(expected) if isinstance(expected, Mapping) else dict.fromkeys(expected)
        have = self.topics
        names = []
        for topic, msgtype in wanted.items():
            name = topic_name(topic)
            if name not in have:
                listing = ', '.join(f'{t} ({m})' for t, m in sorted(have.items()))
                raise BagError(f'bag {self.path} has no topic {name!r}; it has: '
                               f'{listing or "no topics"}')
            if msgtype is not None and have[name] != msgtype:
                raise BagError(f'topic {name!r} in bag {self.path} has type {have[name]}, '
                               f'expected {msgtype}')
            names.append(name)
        return names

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
        have = self.topics
        for name in self._checked_topics(expected):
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
        decode, _ = self._decoder(connections)
        for connection, log_time, raw in self._messages(connections):
            topic, log_time = topic_name(connection.topic), int(log_time)
            record = decode(connection, topic, log_time, raw)
            if record is not None:
                yield topic, log_time, record

    def _decoder(self, connections: Collection[Connection]
                 ) -> tuple[Callable[[Connection, str, int, bytes], Record | None],
                            dict[int, bool]]:
        """
        Return what decodes a message of ``connections`` (None: skipped, counted).

        And, by ``id`` of each connection, whether its messages are the Jazzy fixed layouts
        of :mod:`.cdr` (the bag defines their types as Jazzy does).
        """
        # The fixed-layout decoder where the bag defines the type as Jazzy does (rosbags'
        # generic one costs 25 us a message); whatever it does not take, rosbags decodes.
        typestore = getattr(self._reader, 'typestore', None)
        if typestore is None:
            typestore = jazzy_typestore()
        fast = {id(c): same_definitions(typestore, c.msgtype) for c in connections}
        ordinal: dict[tuple[str, int], int] = {}

        def decode(connection: Connection, topic: str, log_time: int,
                   raw: bytes) -> Record | None:
            record = decode_record(raw, connection.msgtype) if fast[id(connection)] else None
            if record is None:
                try:
                    record = record_from_cdr(raw, connection.msgtype,
                                             self._reader.deserialize)
                except RecordError as exc:
                    self._skip(topic, exc.reason, log_time, ordinal, exc)
                    return None
            return record
        return decode, fast

    def blocks(self, topics: Mapping[str, str], size: int = _ARRAYS_CHUNK
               ) -> Iterator[tuple[str, DoublesBlock | list[Record]]]:
        """
        Yield the records of some topics, up to ``size`` messages of a topic at a time.

        Each topic's messages come in their log-time order (as :meth:`records` gives
        them), the topics' blocks interleaved as their messages fill them. A block whose
        messages share one fixed layout (Odometry, JointState; every byte but the stamp
        and the doubles the same) comes as one :class:`~tethered_ukf.bag.cdr.DoublesBlock`
        (:func:`~tethered_ukf.bag.cdr.decode_doubles`: 0.3-0.7 µs a message against
        16-38 µs one by one, the shipped bag's truth on the 2-core test machine); any
        other as the list of its records, decoded and skipped as
        :meth:`records` does.

        Parameters
        ----------
        topics
            Topic -> expected type, each checked first (:meth:`require`).
        size
            Messages per block (memory: one block's messages per topic).

        Yields
        ------
        tuple
            ``(topic, block)`` with the topic fully qualified.

        """
        if size < 1:
            raise ValueError(f'blocks: size {size} must be at least 1')
        self.require(topics)
        names = [topic_name(t) for t in topics]
        connections = [c for t in names for c in self._connections[t]]
        decode, fast = self._decoder(connections)
        pending: dict[str, list[tuple[Connection, int, bytes]]] = {t: [] for t in names}

        def flush(topic: str) -> tuple[str, DoublesBlock | list[Record]]:
            items = pending[topic]
            pending[topic] = []
            kinds = {id(c) for c, _, _ in items}
            first = items[0][0]
            if len(kinds) == 1 and fast[id(first)]:
                block = decode_doubles([raw for _, _, raw in items], first.msgtype)
                if block is not None:
                    return topic, block
            records = [decode(c, topic, log_time, raw) for c, log_time, raw in items]
            return topic, [r for r in records if r is not None]

        for connection, log_time, raw in self._messages(connections):
            topic = topic_name(connection.topic)
            pending[topic].append((connection, int(log_time), bytes(raw)))
            if len(pending[topic]) == size:
                yield flush(topic)
        for topic in names:
            if pending[topic]:
                yield flush(topic)

    def _skip(self, topic: str, reason: str, log_time: int,
              ordinal: dict[tuple[str, int], int], exc: Exception) -> None:
        """Count one skipped message, once per message however often it is read."""
        # Messages of one topic sharing a log time are told apart by their order.
        n = ordinal[(topic, log_time)] = ordinal.get((topic, log_time), -1) + 1
        key = (topic, reason, log_time, n)
        if key in self._seen:
            return
        self._seen.add(key)
        self.problems.skipped[(topic, reason)] = self.problems.skipped.get((topic, reason),
                                                                           0) + 1
        self.problems.first_errors.setdefault((topic, reason), f'{type(exc).__name__}: {exc}')

    def _messages(self, connections: Collection[Connection], start: int | None = None,
                  stop: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """Yield the storage's messages; a storage error ends them, noted in problems."""
        read = 0
        iterator = self._reader.messages(connections=connections, start=start, stop=stop) \
            if self._indexed is None else self._indexed_messages(connections, start, stop)
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                return
            except Exception as exc:  # noqa: B902  a damaged chunk or page inside the file
                line = f'{self.path.name}: unreadable after {read} messages ({exc})'
                if line not in self.problems.damage:
                    self.problems.damage.append(line)
                return
            read += 1
            yield item

    def _indexed_messages(self, connections: Collection[Connection], start: int | None,
                          stop: int | None) -> Iterator[tuple[Connection, int, bytes]]:
        assert self._indexed is not None
        wanted = {id(c) for c in connections}
        by_channel = {cid: c for cid, c in self._channels.items() if id(c) in wanted}
        for cid, log_time, data in self._indexed.messages(by_channel, start, stop):
            yield by_channel[cid], log_time, data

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
        names = list(self.topics) if topics is None else self._checked_topics(topics)
        connections = [c for t in names for c in self._connections[t]]
        for connection, log_time, raw in self._messages(connections, start_ns, stop_ns):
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
        kind = self.topics[name]
        # Stacked a chunk at a time: every record of the topic at once (an Odometry record
        # holds two 6x6 covariances, over 1 kB) would take hundreds of MB for an hour's bag.
        chunks: list[TopicArrays] = []
        logs: list[int] = []
        records: list[Record] = []

        def stack() -> None:
            done = sum(len(c) for c in chunks)
            chunks.append(_stack(name, kind, logs, records, done,
                                 chunks[0].names if chunks else None))
            logs.clear()
            records.clear()

        for _, log_time, record in self.records([name]):
            logs.append(log_time)
            records.append(record)
            if len(records) == _ARRAYS_CHUNK:
                stack()
        if records or not chunks:
            stack()
        return _concatenate(chunks)
