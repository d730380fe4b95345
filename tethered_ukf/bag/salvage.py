"""
Reading MCAP files that ``rosbags`` cannot open: cut short, or without their summary.

``rosbags`` reads an MCAP through its summary and footer at the end of the file, so a file
cut anywhere (a recorder killed, a copy interrupted) is refused as a whole ("File end
magic is invalid."). :class:`SalvagedMcap` reads such files front to back with the
``mcap`` library's stream reader instead, record by record, and keeps every message of
every whole chunk (or unchunked message) before the damage; it offers the small part of
``rosbags.highlevel.AnyReader`` that :class:`tethered_ukf.bag.BagReader` uses.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from rosbags.interfaces import (Connection, ConnectionExtRosbag2, MessageDefinition,
                                MessageDefinitionFormat)
from rosbags.rosbag2.metadata import parse_qos

from .messages import jazzy_typestore

__all__ = ['SalvagedFile', 'SalvagedMcap']


@dataclass(frozen=True)
class SalvagedFile:
    """What could be read of one MCAP file."""

    path: Path
    size_bytes: int
    messages: int
    #: The file reached its footer: nothing is missing at the end.
    complete: bool
    #: Bytes from the end of the last whole record read to the end of the file.
    unread_bytes: int
    #: Chunks skipped inside the file (bad compression or CRC).
    damaged_chunks: int = 0
    #: Why reading stopped early, for a person (empty when complete).
    error: str = ''

    def describe(self) -> str:
        """One line naming the damage, or '' for a whole, undamaged file."""
        parts = []
        if not self.complete:
            parts.append(f'{self.path.name}: truncated after {self.messages} messages '
                         f'(no MCAP footer; the last {self.unread_bytes} of '
                         f'{self.size_bytes} bytes are not whole records)')
        if self.damaged_chunks:
            parts.append(f'{self.path.name}: {self.damaged_chunks} damaged chunk(s) skipped')
        return '; '.join(parts)


class SalvagedMcap:
    """
    MCAP files read front to back, as far as whole records go.

    The messages are kept in memory (a 50 s simulated bag holds about 20 MB of them) and
    served in log-time order, ties in file order, as ``rosbags`` serves them.

    Parameters
    ----------
    files
        The MCAP files of one bag, in order.

    """

    def __init__(self, files: Sequence[Path]) -> None:
        self.files: list[SalvagedFile] = []
        self.connections: list[Connection] = []
        by_key: dict[tuple[str, str], int] = {}
        counts: dict[int, int] = {}
        messages: list[tuple[int, int, bytes]] = []
        for path in files:
            channel_ids: dict[int, int] = {}
            found = self._read_file(Path(path), channel_ids, by_key, messages, counts)
            self.files.append(found)
        messages.sort(key=itemgetter(0))   # stable: ties keep their order in the file
        self._messages = messages
        self.connections = [c._replace(msgcount=counts.get(c.id, 0)) for c in self.connections]
        self._by_id = {c.id: c for c in self.connections}
        self.start_time = messages[0][0] if messages else 0
        self.end_time = messages[-1][0] + 1 if messages else 0   # exclusive, as rosbags

    def _read_file(self, path: Path, channel_ids: dict[int, int],
                   by_key: dict[tuple[str, str], int], messages: list[tuple[int, int, bytes]],
                   counts: dict[int, int]) -> SalvagedFile:
        schemas: dict[int, Schema] = {}
        size = path.stat().st_size
        read = damaged = 0
        complete = False
        error = ''
        good_end = 0

        def take(record: Any) -> None:
            nonlocal read
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channel_ids[record.id] = self._connection(record, schemas.get(record.schema_id),
                                                          by_key)
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                cid = channel_ids[record.channel_id]
                messages.append((int(record.log_time), cid, bytes(record.data)))
                counts[cid] = counts.get(cid, 0) + 1
                read += 1

        with open(path, 'rb') as stream:
            # A length field of a cut record can be garbage: never allocate past the file.
            reader = StreamReader(stream, emit_chunks=True, record_size_limit=size)
            try:
                for record in reader.records:
                    if isinstance(record, Chunk):
                        try:
                            inner = breakup_chunk(record, validate_crc=True)
                        except Exception:  # noqa: B902  zstd, lz4, CRC: skip this chunk only
                            damaged += 1
                            inner = []
                        for r in inner:
                            take(r)
                    else:
                        take(record)
                    if isinstance(record, Footer):
                        complete = True
                    good_end = stream.tell()
                complete = True
            except Exception as exc:  # noqa: B902  a cut record: EndOfFile, struct.error, ...
                error = f'{type(exc).__name__}: {exc}'
        return SalvagedFile(path, size, read, complete, 0 if complete else size - good_end,
                            damaged, error)

    def _connection(self, channel: Channel, schema: Schema | None,
                    by_key: dict[tuple[str, str], int]) -> int:
        """Return the id of the connection of a channel: one per topic and type."""
        msgtype = schema.name if schema is not None else ''
        key = (channel.topic, msgtype)
        if key not in by_key:
            try:
                qos = parse_qos(channel.metadata.get('offered_qos_profiles', ''))
            except Exception:  # noqa: B902  QoS only guides a player; never lose data for it
                qos = []
            encoding = schema.encoding if schema is not None else ''
            msgdef = MessageDefinition(
                MessageDefinitionFormat.IDL if encoding == 'ros2idl'
                else MessageDefinitionFormat.MSG,
                schema.data.decode('utf-8', 'replace') if schema is not None else '')
            by_key[key] = len(self.connections) + 1
            self.connections.append(Connection(
                id=by_key[key], topic=channel.topic, msgtype=msgtype, msgdef=msgdef, digest='',
                msgcount=0, ext=ConnectionExtRosbag2(channel.message_encoding, qos),
                owner=self))
        return by_key[key]

    def messages(self, connections: Collection[Connection] = (), start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """
        Yield ``(connection, log_time_ns, data)`` in log-time order.

        Parameters
        ----------
        connections
            Only these (empty: all).
        start, stop
            Only log times in ``[start, stop)`` (None: no bound), ns.

        """
        ids = {c.id for c in connections}
        for log_time, cid, data in self._messages:
            if ids and cid not in ids:
                continue
            if (start is not None and log_time < start) or (stop is not None and
                                                            log_time >= stop):
                continue
            yield self._by_id[cid], log_time, data

    @staticmethod
    def deserialize(data: bytes, msgtype: str) -> Any:
        """Deserialise CDR bytes with the Jazzy typestore."""
        return jazzy_typestore().deserialize_cdr(data, msgtype)

    def close(self) -> None:
        """Nothing to close: the files were read whole at construction."""
