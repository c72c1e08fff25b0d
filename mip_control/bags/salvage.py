"""Bags that were never closed: read what is on disk, and repair them (no rclpy).

A recorder killed by SIGKILL leaves no ``metadata.yaml``, and an MCAP file without its
summary and footer, which rosbags and ``ros2 bag`` refuse. What is on disk is still
usable: :meth:`mip_control.bags.writer.BagWriter.flush` closes an MCAP chunk or commits
the SQLite 3 transaction at least once a second while recording.

MCAP (https://mcap.dev/spec): after the 8 magic bytes the file is a sequence of records
``<opcode uint8><content length uint64><content>`` (little endian). A Chunk (0x06) holds
``message_start_time, message_end_time, uncompressed_size`` (uint64),
``uncompressed_crc`` (uint32), ``compression`` (string) and ``records`` (uint64-prefixed
bytes): Schema (0x03), Channel (0x04) and Message (0x05) records, which may also stand
outside chunks. :func:`salvage_messages` walks the records, yields the messages of every
complete chunk and stops at the first record the file does not hold in full (the cut of a
killed writer or of a truncated copy); the bytes from there on are reported as lost.

SQLite 3: the ``.db3`` is read directly (``topics`` and ``messages`` tables); opening it
rolls back the transaction the killed writer had not committed.
"""
from __future__ import annotations

import shutil
import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

from mip_control.bags.reader import BagError, relative_name
from mip_control.bags.writer import BagWriter, typestore

__all__ = ['Topic', 'SalvageReport', 'storage_file', 'needs_salvage', 'salvage_messages',
           'read_salvaged', 'repair_bag']

MAGIC = b'\x89MCAP0\r\n'
_FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_RECORD = struct.Struct('<BQ')                         # opcode, content length
_CHUNK_HEAD = struct.Struct('<QQQI')                   # start, end, uncompressed size, crc


class Topic(NamedTuple):
    """A topic found in a salvaged bag (``offered_qos_profiles`` as rosbag2 stores it)."""

    name: str
    msgtype: str
    offered_qos_profiles: str = ''


@dataclass
class SalvageReport:
    """What :func:`salvage_messages` recovered from ``storage_file``.

    ``lost_bytes`` counts the bytes at the end of an MCAP file that are no complete record
    plus the bytes of chunks that could not be decoded; ``None`` for SQLite 3, where the
    uncommitted transaction is rolled back and its size is unknown.
    """

    storage_file: Path
    size: int = 0
    messages: int = 0
    chunks: int = 0
    lost_bytes: int | None = 0
    topics: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        """One line for the user: what was salvaged and what was lost."""
        name = self.storage_file.name
        if self.lost_bytes is None:
            return (f'salvaged {self.messages} messages from the committed transactions of '
                    f'{name} (what came after the last commit is lost)')
        return (f'salvaged {self.messages} messages in {self.chunks} complete chunks of '
                f'{name}; {self.lost_bytes} of {self.size} bytes at the end lost')


def storage_file(bag_path: str | Path) -> Path:
    """The one ``.mcap`` or ``.db3`` file of bag directory ``bag_path``.

    Raises
    ------
    BagError
        No such file, or several.
    """
    bag = Path(bag_path)
    files = sorted(bag.glob('*.mcap')) + sorted(bag.glob('*.db3')) if bag.is_dir() else []
    if len(files) != 1:
        raise BagError(f'{bag}: not a bag directory with one .mcap or .db3 file '
                       f"(found {', '.join(f.name for f in files) or 'none'})")
    return files[0]


def needs_salvage(bag_path: str | Path) -> bool:
    """True for a bag directory without ``metadata.yaml`` or whose MCAP has no end magic."""
    bag = Path(bag_path)
    try:
        path = storage_file(bag)
    except BagError:
        return False                 # not for us: the normal reader says what is wrong
    if not (bag / 'metadata.yaml').exists():
        return True
    if path.suffix != '.mcap':
        return False
    with path.open('rb') as f:
        f.seek(max(0, path.stat().st_size - len(MAGIC)))
        return f.read() != MAGIC


def _string(buf: bytes, pos: int) -> tuple[bytes, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError('string past the end of its record')
    return buf[pos + 4:end], end


def _qos_of(metadata: bytes) -> str:
    """``offered_qos_profiles`` from a Channel's metadata map (pairs of strings)."""
    pos = 0
    while pos < len(metadata):
        key, pos = _string(metadata, pos)
        value, pos = _string(metadata, pos)
        if key == b'offered_qos_profiles':
            return value.decode()
    return ''


def _records(buf: bytes) -> Iterator[tuple[int, bytes]]:
    """``(opcode, content)`` of the records of ``buf`` (ValueError for a cut one)."""
    pos = 0
    while pos + _RECORD.size <= len(buf):
        op, n = _RECORD.unpack_from(buf, pos)
        start = pos + _RECORD.size
        if start + n > len(buf):
            raise ValueError(f'record 0x{op:02x} runs past the end of its chunk')
        yield op, buf[start:start + n]
        pos = start + n


def _chunk_records(content: bytes) -> bytes:
    """The (decompressed) records of a Chunk record's content."""
    from rosbags.rosbag2.storage_mcap import decompress  # '', lz4, zstd; size and crc
    _, _, size, crc = _CHUNK_HEAD.unpack_from(content, 0)
    compression, pos = _string(content, _CHUNK_HEAD.size)
    (n,) = struct.unpack_from('<Q', content, pos)
    data = content[pos + 8:pos + 8 + n]
    if len(data) != n:
        raise ValueError('chunk records past the end of the chunk')
    return decompress(data, compression.decode(), size, crc)


class _Channels:
    """Schema and Channel records seen so far; Message records to ``(Topic, t, data)``."""

    def __init__(self):
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, Topic] = {}

    def messages(self, records: Iterable[tuple[int, bytes]]) -> list[tuple[Topic, int, bytes]]:
        out = []
        for op, rec in records:
            if op == _SCHEMA:
                (sid,) = struct.unpack_from('<H', rec, 0)
                self.schemas[sid] = _string(rec, 2)[0].decode()
            elif op == _CHANNEL:
                cid, sid = struct.unpack_from('<HH', rec, 0)
                topic, pos = _string(rec, 4)
                _, pos = _string(rec, pos)                          # message encoding
                meta, _ = _string(rec, pos)
                if sid in self.schemas:
                    self.channels[cid] = Topic(topic.decode(), self.schemas[sid], _qos_of(meta))
            elif op == _MESSAGE:
                cid, _, log_time, _ = struct.unpack_from('<HIQQ', rec, 0)
                if cid in self.channels:
                    out.append((self.channels[cid], log_time, rec[22:]))
        return out


def _mcap_messages(path: Path, report: SalvageReport) -> Iterator[tuple[Topic, int, bytes]]:
    from rosbags.rosbag2 import ReaderError  # a bad size or crc
    seen = _Channels()
    lost = 0
    with path.open('rb') as f:
        head = f.read(len(MAGIC))
        if head != MAGIC[:len(head)]:
            raise BagError(f'{path}: not an MCAP file (no magic at the start)')
        pos = len(head)
        while pos + _RECORD.size <= report.size:
            op, n = _RECORD.unpack(f.read(_RECORD.size))
            end = pos + _RECORD.size + n
            if end > report.size:
                break                                       # cut inside this record
            if op == _FOOTER:
                pos = report.size                           # complete file
                break
            if op in (_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK):
                content = f.read(n)
                try:
                    if op == _CHUNK:
                        batch = seen.messages(_records(_chunk_records(content)))
                        report.chunks += 1
                    else:
                        batch = seen.messages([(op, content)])
                except (ValueError, struct.error, RuntimeError, ReaderError):
                    lost += _RECORD.size + n                # damaged record: skipped
                    batch = []
                yield from batch
            else:
                f.seek(n, 1)                                # index, statistics, ...
            pos = end
    report.lost_bytes = lost + report.size - pos


def _sqlite_messages(path: Path, report: SalvageReport) -> Iterator[tuple[Topic, int, bytes]]:
    report.lost_bytes = None
    conn = sqlite3.connect(path)        # read-write: a hot journal is rolled back
    try:
        cols = {row[1] for row in conn.execute('PRAGMA table_info(topics)')}
        qos = 'offered_qos_profiles' if 'offered_qos_profiles' in cols else "''"
        topics = {tid: Topic(name, msgtype, q) for tid, name, msgtype, q in conn.execute(
            f'SELECT id, name, type, {qos} FROM topics')}
        for tid, t, data in conn.execute(
                'SELECT topic_id, timestamp, data FROM messages ORDER BY id'):
            yield topics[tid], t, bytes(data)
    except (sqlite3.DatabaseError, KeyError) as exc:
        raise BagError(f'{path}: cannot read the database: {exc}') from None
    finally:
        conn.close()


def salvage_messages(bag_path: str | Path,
                     report: SalvageReport | None = None) -> Iterator[tuple[Topic, int, bytes]]:
    """``(topic, bag timestamp ns, CDR bytes)`` of every message on disk, in file order.

    ``report`` (a :class:`SalvageReport` of :func:`storage_file`) is filled in as the
    messages are read; its totals are final once the iterator is exhausted.

    Raises
    ------
    BagError
        Not a bag directory, not MCAP, or an unreadable database.
    """
    path = storage_file(bag_path)
    if report is None:
        report = SalvageReport(path)
    report.size = path.stat().st_size
    reader = _mcap_messages if path.suffix == '.mcap' else _sqlite_messages
    for topic, t, data in reader(path, report):
        report.messages += 1
        report.topics[topic.name] = report.topics.get(topic.name, 0) + 1
        yield topic, t, data


def read_salvaged(bag_path: str | Path, topics: Iterable[str] | None = None,
                  namespace: str = '') -> tuple[dict[str, list[tuple[int, object]]],
                                                SalvageReport]:
    """:func:`mip_control.bags.reader.read_topics` for a bag that was not closed.

    Returns the same ``{relative topic: [(t_ns, message), ...]}`` (each list in time
    order) and the :class:`SalvageReport`.
    """
    wanted = None if topics is None else {t.lstrip('/') for t in topics}
    out: dict[str, list] = {t: [] for t in wanted or ()}
    report = SalvageReport(storage_file(bag_path))
    store = typestore()
    for topic, t, data in salvage_messages(bag_path, report):
        rel = relative_name(topic.name, namespace)
        if rel is not None and (wanted is None or rel in wanted):
            out.setdefault(rel, []).append((t, store.deserialize_cdr(data, topic.msgtype)))
    for msgs in out.values():
        msgs.sort(key=lambda m: m[0])                     # stable: file order at equal t
    return out, report


def repair_bag(bag_path: str | Path) -> tuple[SalvageReport, Path]:
    """Rewrite an unclosed bag as a complete one (summary, footer, ``metadata.yaml``).

    The salvaged messages go to a new bag of the same storage, which takes the place of
    ``bag_path``; the original directory is kept as ``<bag_path>.orig``. Returns the
    report and the path of the original.

    Raises
    ------
    BagError
        The bag is complete already, ``.orig`` exists, or the bag cannot be read.
    """
    from rosbags.rosbag2.metadata import parse_qos
    bag = Path(bag_path)
    src = storage_file(bag)
    if not needs_salvage(bag):
        raise BagError(f'{bag}: the bag is complete (it has metadata.yaml, and its MCAP a '
                       'footer); nothing to repair')
    keep = bag.with_name(bag.name + '.orig')
    if keep.exists():
        raise BagError(f'{keep} exists already; move it away to repair {bag} again')
    tmp = bag.with_name(f'.{bag.name}.repair')
    shutil.rmtree(tmp, ignore_errors=True)
    report = SalvageReport(src)
    try:
        with BagWriter(tmp / bag.name, 'mcap' if src.suffix == '.mcap' else 'sqlite3') as out:
            for topic, t, data in salvage_messages(bag, report):
                if not out.has_topic(topic.name):
                    out.add_topic(topic.name, topic.msgtype,
                                  parse_qos(topic.offered_qos_profiles)
                                  if topic.offered_qos_profiles else ())
                out.write(topic.name, t, data)
            out.set_custom_data('mip_record.repaired', report.line())
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    bag.rename(keep)
    (tmp / bag.name).rename(bag)
    tmp.rmdir()
    return report, keep
