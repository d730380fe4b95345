"""The bag reader's chunk reading and the writer's record appending against ``rosbags``."""

from pathlib import Path
import re

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from tethered_ukf import bag
from tethered_ukf.bag import reader as reader_module, writer as writer_module
from tethered_ukf.bag.cdr import decode_record
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.replay import replay

SHIPPED = default_config_path('x').parent.parent / 'bags' / 'experiment1_seed1'
EPOCH_NS = 1000 * 10 ** 9
TOPICS = [('/odom', bag.ODOMETRY, 'reliable'), ('/joints', bag.JOINT_STATE, 'sensor'),
          ('/pose', bag.POSE_STAMPED, 'latched')]


def messages(n=6000):
    """Odometry, joint states and poses, over 1 MiB, log times out of order and repeated."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        # every 7th message logged 100 ms early (so chunks overlap in log time), every 5th
        # at its predecessor's time
        log_ns = EPOCH_NS + 10_000_000 * i - (100_000_000 if i % 7 == 3 else 0)
        if i % 5 == 0 and out:
            log_ns = out[-1][1]
        v = rng.normal(size=6)
        kind = i % 3
        if kind == 0:
            msg = bag.odometry_message(log_ns, 'world', 'platform', v[:3], [1, 0, 0, 0],
                                       v[3:], v[:3], rng.uniform(size=6), rng.uniform(size=6))
        elif kind == 1:
            msg = bag.joint_state_message(log_ns, 'base_link', ['a', 'bb'], v[:2], v[2:4])
        else:
            msg = bag.pose_stamped_message(log_ns, 'anchor', v[:3], [0, 1, 0, 0])
        out.append((TOPICS[kind][0], log_ns, bag.serialize(msg)))
    return out


def files(path):
    return {p.name: p.read_bytes() for p in sorted(Path(path).iterdir())}


def rosbags_write(path, topics, items, compress=True, custom_data=None):
    """Write a bag with ``rosbags``' own ``Writer.write``, as BagWriter configures it."""
    writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    for key, value in (custom_data or {}).items():
        writer.set_custom_data(key, value)
    writer.open()
    connections = {t: writer.add_connection(t, m, typestore=bag.TYPESTORE,
                                            offered_qos_profiles=[bag.QOS_PROFILES[q]])
                   for t, m, q in topics}
    for topic, log_ns, data in items:
        writer.write(connections[topic], log_ns, data)
    writer.close()


def rosbags_read(path, topics=None, start=None, stop=None):
    with AnyReader([Path(path)], default_typestore=bag.TYPESTORE) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        return [(c.topic, t, c.msgtype, bytes(d))
                for c, t, d in reader.messages(connections, start=start, stop=stop)]


@pytest.mark.parametrize('compress', [True, False])
def test_the_writer_writes_the_bytes_rosbags_writes(tmp_path, compress):
    items = messages()
    custom = {'tethered_ukf.test': 'fast io'}
    with bag.BagWriter(tmp_path / 'a' / 'bag', TOPICS, compress=compress,
                       custom_data=custom) as writer:
        assert writer._appender is not None         # the record appender, not rosbags'
        for i, (topic, log_ns, data) in enumerate(items):
            if i % 11 == 0 and len(data) % 4 == 0:
                data = memoryview(data).cast('I')   # counted in bytes, not in items
            writer.write(topic, log_ns, data)
    rosbags_write(tmp_path / 'b' / 'bag', TOPICS, items, compress, custom)
    mine, theirs = files(tmp_path / 'a' / 'bag'), files(tmp_path / 'b' / 'bag')
    assert list(mine) == ['bag.mcap', 'metadata.yaml']
    assert mine == theirs
    with bag.BagReader(tmp_path / 'a' / 'bag') as reader:
        assert reader.message_count('/odom') == 2000
        assert len(reader._indexed._chunks) >= 2


@pytest.mark.parametrize('compress', [True, False])
def test_writing_many_at_once_writes_the_bytes_rosbags_writes(tmp_path, compress):
    items = messages()
    with bag.BagWriter(tmp_path / 'a' / 'bag', TOPICS, compress=compress) as writer:
        # batches of 1 to 12 (chunks close inside them), topics given without the slash
        # too, a message object among the bytes, and single writes between batches
        i, size = 0, 1
        while i < len(items):
            batch = [(t.lstrip('/') if j % 2 else t, n, d) for j, (t, n, d) in
                     enumerate(items[i:i + size])]
            if size == 4:
                topic, log_ns, data = batch[0]
                batch[0] = (topic, log_ns, bag.TYPESTORE.deserialize_cdr(
                    data, {t: m for t, m, _ in TOPICS}['/' + topic.lstrip('/')]))
            writer.write_many(batch)
            i += size
            if i < len(items):
                writer.write(*items[i])
                i += 1
            size = size % 12 + 1
        with pytest.raises(bag.BagError, match='not declared'):
            writer.write_many([('/odom', EPOCH_NS, b'x'), ('/nowhere', EPOCH_NS, b'x')])
        assert writer.counts == {'/odom': 2000, '/joints': 2000, '/pose': 2000}
    rosbags_write(tmp_path / 'b' / 'bag', TOPICS, items, compress)
    assert files(tmp_path / 'a' / 'bag') == files(tmp_path / 'b' / 'bag')
    with bag.BagReader(tmp_path / 'a' / 'bag') as reader:
        assert len(reader._indexed._chunks) >= 2


def test_the_writer_writes_what_rosbags_writes_after_an_error(tmp_path):
    items = messages(300)
    with pytest.raises(ZeroDivisionError):
        with bag.BagWriter(tmp_path / 'a' / 'bag', TOPICS) as writer:
            for topic, log_ns, data in items:
                writer.write(topic, log_ns, data)
            1 / 0
    rosbags_write(tmp_path / 'b' / 'bag', TOPICS, items)
    assert files(tmp_path / 'a' / 'bag') == files(tmp_path / 'b' / 'bag')


def test_the_reader_yields_what_rosbags_yields(tmp_path):
    items = messages()
    rosbags_write(tmp_path / 'bag', TOPICS, items)
    with bag.BagReader(tmp_path / 'bag') as reader:
        assert reader._indexed is not None
        # chunks overlap in log time here: the merge, not the file order, decides
        chunks = reader._indexed._chunks
        assert any(b.message_start_time < a.message_end_time for a, b in zip(chunks, chunks[1:]))
        assert list(reader.raw_messages()) == rosbags_read(tmp_path / 'bag')
        first, last = items[0][1], items[-1][1]
        for topics, start, stop in ((['/joints'], None, None),
                                    (['/odom', '/pose'], first + 10 ** 9, None),
                                    (None, first + 20_000_000_000, last - 5 * 10 ** 9),
                                    (['/pose'], last + 1, None)):
            assert list(reader.raw_messages(topics, start_ns=start, stop_ns=stop)) == \
                rosbags_read(tmp_path / 'bag', topics, start, stop)
        records = list(reader.records())
    assert len(records) == len(items)
    # the same records as rosbags' deserialisation of the same messages, in its order
    for (topic, log_ns, record), (topic_r, log_r, msgtype, data) in zip(
            records, rosbags_read(tmp_path / 'bag')):
        assert (topic, log_ns) == (topic_r, log_r)
        reference = bag.record_from_message(bag.TYPESTORE.deserialize_cdr(data, msgtype),
                                            msgtype)
        assert_records_equal(record, reference)


def assert_records_equal(a, b):
    assert type(a) is type(b)
    for name, value in vars(a).items():
        other = vars(b)[name]
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, other)
        else:
            assert value == other


def test_the_shipped_bag_reads_as_rosbags_reads_it():
    with bag.BagReader(SHIPPED) as reader:
        assert reader._indexed is not None
        mine = list(reader.raw_messages())
    theirs = rosbags_read(SHIPPED)
    assert len(mine) == len(theirs) == 36050
    assert mine == theirs


def test_a_chunk_that_does_not_decompress_ends_the_reading_where_rosbags_stops(tmp_path):
    rosbags_write(tmp_path / 'bag', TOPICS, messages())
    mcap = tmp_path / 'bag' / 'bag.mcap'
    with bag.BagReader(tmp_path / 'bag') as reader:
        second = reader._indexed._chunks[1]
    data = bytearray(mcap.read_bytes())
    # the second chunk's zstd frame magic (after its 9 + 28 byte head, "zstd", the size)
    at = second.chunk_start_offset + 9 + 28 + 4 + 4 + 8
    assert data[at:at + 4] == b'\x28\xb5\x2f\xfd'
    data[at:at + 4] = b'\0\0\0\0'
    mcap.write_bytes(bytes(data))
    expected = []
    with pytest.raises(Exception):     # rosbags' ReaderError, after the messages before it
        with AnyReader([tmp_path / 'bag'], default_typestore=bag.TYPESTORE) as rb:
            for c, t, d in rb.messages():
                expected.append((c.topic, t, c.msgtype, bytes(d)))
    with bag.BagReader(tmp_path / 'bag') as reader:
        assert reader._indexed is not None
        got = list(reader.raw_messages())
        (line,) = reader.problems.damage
    assert got == expected and 0 < len(got) < 6000
    assert line.startswith(f'bag: unreadable after {len(got)} messages (chunk at '
                           f'{second.chunk_start_offset} does not decompress')


def first_seconds(source, target, seconds):
    """Copy the first ``seconds`` of a bag, every topic, into a new bag."""
    with bag.BagReader(source) as reader:
        topics = list(reader.topics.items())
        stop = reader.start_ns + int(seconds * 1e9)
        with bag.BagWriter(target, topics) as writer:
            for topic, log_ns, _, data in reader.raw_messages(stop_ns=stop):
                writer.write(topic, log_ns, data)
    return target


#: The diagnostics' reason that the replay's own wall-clock step time is long.
_SLOW = re.compile(r'mean step time [\d.]+ ms leaves no margin in the [\d.]+ ms period(; )?')


def test_a_replay_writes_the_same_bag_with_rosbags_reading_and_writing(
        tmp_path, monkeypatch):
    source = first_seconds(SHIPPED, tmp_path / 'input', 8.0)
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    fast = replay(source, settings, out=tmp_path / 'fast' / 'out', copy_inputs=True)
    # the reference: rosbags reads every message and writes every record
    monkeypatch.setattr(reader_module.BagReader, '_open_indexed', lambda self, mcap: None)
    monkeypatch.setattr(writer_module._McapAppender, 'applies', staticmethod(lambda w: False))
    slow = replay(source, settings, out=tmp_path / 'slow' / 'out', copy_inputs=True)
    assert fast.count == slow.count > 700
    for name in ('stamp_s', 'state', 'variance', 'nis'):
        np.testing.assert_array_equal(getattr(fast.series, name), getattr(slow.series, name))
    assert (tmp_path / 'fast' / 'out' / 'metadata.yaml').read_bytes() == \
        (tmp_path / 'slow' / 'out' / 'metadata.yaml').read_bytes()
    mine, theirs = rosbags_read(tmp_path / 'fast' / 'out'), rosbags_read(tmp_path / 'slow' / 'out')
    assert [m[:3] for m in mine] == [m[:3] for m in theirs]
    counts = {}
    for (topic, _, msgtype, data), (*_, reference) in zip(mine, theirs):
        counts[topic] = counts.get(topic, 0) + 1
        if topic != '/diagnostics':
            assert data == reference
            continue
        # the same diagnostics but for the tick's wall time, which no two runs share (on a
        # loaded machine it may also add its warning to one run's message and level)
        a, b = (bag.TYPESTORE.deserialize_cdr(d, msgtype) for d in (data, reference))
        assert len(a.status) == len(b.status) == 6
        for x, y in zip(a.status, b.status):
            assert (x.name, _SLOW.sub('', x.message)) == (y.name, _SLOW.sub('', y.message))
            if not (_SLOW.search(x.message) or _SLOW.search(y.message)):
                assert x.level == y.level
            assert [(v.key, v.value) for v in x.values if 'step time' not in v.key] == \
                [(v.key, v.value) for v in y.values if 'step time' not in v.key]
    assert counts['/tethered_ukf/odom'] == counts['/tethered_ukf/pose'] == fast.count
    assert counts['/imu/data'] == 800 and counts['/diagnostics'] >= 7


def test_a_decoded_layout_is_reused_only_for_messages_of_that_layout():
    """Messages of one type and size in turn: each decodes as rosbags decodes it."""
    pairs = [   # each pair: one size, other strings or counts
        bag.joint_state_message(1, 'base_link', ['a', 'b'], [1.0, 2.0], [3.0, 4.0]),
        bag.joint_state_message(3, 'base_link', ['a', 'c'], [1.5, 2.5], [3.5, 4.5]),
        bag.joint_state_message(4, 'base_lin_', ['a', 'b'], [1.0, 2.0], [3.0, 4.0]),
        bag.joint_state_message(2, 'base_link', ['ab'], [5.0], [6.0], [7.0]),
        bag.odometry_message(5, 'world', 'platform', [1, 2, 3], [1, 0, 0, 0], [4, 5, 6],
                             [7, 8, 9]),
        bag.odometry_message(6, 'world', 'platfore', [3, 2, 1], [0, 1, 0, 0], [6, 5, 4],
                             [9, 8, 7], np.arange(6.0), np.arange(36.0)),
        bag.imu_message(7, 'imu_link', [0.1, 0.2, 0.3], [0, 0, 9.8]),
        bag.imu_message(8, 'imu_lin2', [0.3, 0.2, 0.1], [0, 9.8, 0],
                        orientation_wxyz=[0, 1, 0, 0]),
        bag.range_message(9, 'alt', 10.0, 0.2, 100.0),
        bag.range_message(10, 'alu', -np.inf, 0.3, 90.0),
        bag.magnetic_field_message(11, 'mag', [1e-5, 2e-5, 3e-5]),
        bag.magnetic_field_message(12, 'maf', [3e-5, 2e-5, 1e-5], [1e-12] * 3),
    ]
    assert len({(m.__msgtype__, len(bag.serialize(m))) for m in pairs}) == 6
    for _ in range(2):                  # the second time every layout is a known one
        for msg in pairs:
            data = bag.serialize(msg)
            # against rosbags' deserialisation (the Range's float32 as stored)
            assert_records_equal(decode_record(data, msg.__msgtype__),
                                 bag.record_from_cdr(data, msg.__msgtype__))
    # a velocity count past the layout's bytes that no longer fits: refused, as before
    good = bag.serialize(pairs[0])
    assert decode_record(good, bag.JOINT_STATE) is not None
    at = len(good) - 4 - 16 - 4 - 4     # effort count, velocity doubles, padding, count
    assert good[at:at + 4] == (2).to_bytes(4, 'little')
    bad = good[:at] + (3).to_bytes(4, 'little') + good[at + 4:]
    assert decode_record(bad, bag.JOINT_STATE) is None
    with pytest.raises(bag.RecordError):
        bag.record_from_cdr(bad, bag.JOINT_STATE)


@pytest.mark.parametrize('compression', ['lz4', 'zstd', ''])
def test_a_bag_the_mcap_library_wrote_reads_as_rosbags_reads_it(tmp_path, compression):
    """Small chunks with CRCs, as ros2's MCAP storage writes them; a bad CRC stops both."""
    from mcap.writer import CompressionType, Writer as McapLibraryWriter

    kind = {'lz4': CompressionType.LZ4, 'zstd': CompressionType.ZSTD,
            '': CompressionType.NONE}[compression]
    with bag.BagReader(SHIPPED) as reader:
        connections = {t: cs[0] for t, cs in reader._connections.items()}
        items = list(reader.raw_messages(stop_ns=reader.start_ns + 3 * 10 ** 9))
    path = tmp_path / 'x.mcap'
    with open(path, 'wb') as stream:
        writer = McapLibraryWriter(stream, chunk_size=100_000, compression=kind,
                                   enable_crcs=True)
        writer.start('ros2', 'test')
        channels = {}
        for topic, c in connections.items():
            schema = writer.register_schema(c.msgtype, 'ros2msg', c.msgdef.data.encode())
            channels[topic] = writer.register_channel(topic, 'cdr', schema)
        for i, (topic, log_ns, _, data) in enumerate(items):
            writer.add_message(channels[topic], log_ns, data, log_ns, sequence=i)
        writer.finish()
    with bag.BagReader(path) as reader:
        assert reader._indexed is not None and len(reader._indexed._chunks) > 5
        assert list(reader.raw_messages()) == rosbags_read(path) == items
        third = reader._indexed._chunks[2]
    if compression:
        return
    # one byte of a message in the third chunk changed: its CRC no longer matches
    data = bytearray(path.read_bytes())
    data[third.chunk_start_offset + third.chunk_length - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    expected = []
    with pytest.raises(Exception, match='checksum'):
        with AnyReader([path], default_typestore=bag.TYPESTORE) as rb:
            for c, t, d in rb.messages():
                expected.append((c.topic, t, c.msgtype, bytes(d)))
    with bag.BagReader(path) as reader:
        got = list(reader.raw_messages())
        (line,) = reader.problems.damage
    assert got == expected == items[:len(got)] and 0 < len(got) < len(items)
    assert f'unreadable after {len(got)} messages (chunk at {third.chunk_start_offset}: ' \
        'CRC mismatch)' in line
