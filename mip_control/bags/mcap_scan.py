"""The messages of an MCAP file that may be cut short or damaged (no rosbags reader).

MCAP (https://mcap.dev/spec): after the 8 magic bytes the file is a sequence of records
``<opcode uint8><content length uint64><content>`` (little endian). A Chunk (0x06) holds
``message_start_time, message_end_time, uncompressed_size`` (uint64),
``uncompressed_crc`` (uint32, 0: not computed), ``compression`` (string) and ``records``
(uint64-prefixed bytes): Schema (0x03), Channel (0x04) and Message (0x05) records, which
may also stand outside chunks. Each chunk is followed by its Message Index records (0x07:
channel id, then ``(log_time, offset)`` pairs), the data section ends with Data End
(0x0F), and the summary section (schemas, channels, chunk indexes, Statistics 0x0B) is
found through the Footer (0x02) before the closing magic.

:func:`scan` walks the records and yields the messages of every chunk that reads. What
does not read is skipped and described (:class:`Scan`): a chunk whose CRC does not match
its records, or whose records do not parse; a stretch of bytes that is no record (a
damaged opcode or length: the walk goes on at the next record that has the form of a
chunk or of a message index, found by its fields); the bytes at the end that are no
complete record (a file cut short). The Message Index records after a damaged chunk say
how many messages of which channel it held, and the Statistics record of an intact
summary how many the whole file held: both feed the loss per topic.
"""
from __future__ import annotations

import mmap
import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, NamedTuple

__all__ = ['MAGIC', 'Topic', 'Scan', 'scan', 'has_end_magic']

MAGIC = b'\x89MCAP0\r\n'
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _STATISTICS, _DATA_END = 0x07, 0x0B, 0x0F
_KNOWN = set(range(0x01, 0x10))
_DATA_OPS = {_HEADER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, 0x09, 0x0C, _DATA_END}
_SUMMARY_OPS = {_FOOTER, _SCHEMA, _CHANNEL, 0x08, 0x0A, _STATISTICS, 0x0D, 0x0E}
_RECORD = struct.Struct('<BQ')                         # opcode, content length
_CHUNK_HEAD = struct.Struct('<QQQI')                   # start, end, uncompressed size, crc
_COMPRESSIONS = {b'': 0, b'lz4': 3, b'zstd': 4}


class Topic(NamedTuple):
    """A topic found in a salvaged bag (``offered_qos_profiles`` as rosbag2 stores it)."""

    name: str
    msgtype: str
    offered_qos_profiles: str = ''


@dataclass
class Scan:
    """What :func:`scan` found: ``chunks`` read, ``damaged`` places (``(offset, what)``),
    ``damaged_bytes``, ``tail`` (bytes at the end that are no complete record), messages
    ``lost`` per channel id as the message indexes tell, ``unknown_loss`` (a damaged
    place whose messages nobody counted), ``expected`` messages per channel id (an intact
    Statistics record) and the ``channels``."""

    chunks: int = 0
    damaged: list[tuple[int, str]] = field(default_factory=list)
    damaged_bytes: int = 0
    tail: int = 0
    lost: Counter = field(default_factory=Counter)
    unknown_loss: bool = False
    expected: dict[int, int] | None = None
    channels: dict[int, Topic] = field(default_factory=dict)
    magic: bool = True


def _string(buf, pos: int) -> tuple[bytes, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError('string past the end of its record')
    return bytes(buf[pos + 4:end]), end


def _qos_of(metadata: bytes) -> str:
    """``offered_qos_profiles`` from a Channel's metadata map (pairs of strings)."""
    pos = 0
    while pos < len(metadata):
        key, pos = _string(metadata, pos)
        value, pos = _string(metadata, pos)
        if key == b'offered_qos_profiles':
            return value.decode()
    return ''


class _Definitions:
    """Schemas and channels seen so far (ValueError, struct.error for a damaged record)."""

    def __init__(self, found: Scan):
        self.schemas: dict[int, str] = {}
        self.channels = found.channels

    def record(self, op: int, rec) -> None:
        if op == _SCHEMA:
            (sid,) = struct.unpack_from('<H', rec, 0)
            self.schemas[sid] = _string(rec, 2)[0].decode()
        elif op == _CHANNEL:
            cid, sid = struct.unpack_from('<HH', rec, 0)
            topic, pos = _string(rec, 4)
            _, pos = _string(rec, pos)                          # message encoding
            meta, _ = _string(rec, pos)
            if sid in self.schemas and cid not in self.channels:
                self.channels[cid] = Topic(topic.decode(), self.schemas[sid], _qos_of(meta))


def _records(buf) -> Iterator[tuple[int, int, memoryview]]:
    """``(offset, opcode, content)`` of the records of ``buf`` (ValueError for a bad one)."""
    pos = 0
    while pos < len(buf):
        if pos + _RECORD.size > len(buf):
            raise ValueError(f'a record header cut at byte {pos} of the chunk')
        op, n = _RECORD.unpack_from(buf, pos)
        start = pos + _RECORD.size
        if op not in _KNOWN or start + n > len(buf):
            raise ValueError(f'no record at byte {pos} of the chunk')
        yield pos, op, buf[start:start + n]
        pos = start + n


def _chunk_form(mm, pos: int, end: int) -> tuple[int, int, int, int, int] | None:
    """``(start, end time, size, crc, records offset)`` if ``pos`` has the form of a chunk."""
    if pos + _RECORD.size + _CHUNK_HEAD.size + 4 > end:
        return None
    op, n = _RECORD.unpack_from(mm, pos)
    content = pos + _RECORD.size
    if op != _CHUNK or content + n > end or n < _CHUNK_HEAD.size + 12:
        return None
    t0, t1, size, crc = _CHUNK_HEAD.unpack_from(mm, content)       # t0 > t1: no messages
    (clen,) = struct.unpack_from('<I', mm, content + _CHUNK_HEAD.size)
    comp = bytes(mm[content + 32:content + 32 + clen]) if clen <= 4 else None
    if comp not in _COMPRESSIONS or n < 40 + clen:
        return None
    (rlen,) = struct.unpack_from('<Q', mm, content + 32 + clen)
    if rlen != n - 40 - clen or (comp == b'' and rlen != size):
        return None
    return t0, t1, size, crc, content + 40 + clen


def _index_form(mm, pos: int, end: int) -> bool:
    """Whether ``pos`` has the form of a Message Index record."""
    if pos + _RECORD.size + 6 > end:
        return False
    op, n = _RECORD.unpack_from(mm, pos)
    if op != _MESSAGE_INDEX or pos + _RECORD.size + n > end:
        return False
    (length,) = struct.unpack_from('<I', mm, pos + _RECORD.size + 2)
    return n == 6 + length and length % 16 == 0 and length > 0


def _next_record(mm, pos: int, end: int) -> int | None:
    """The first offset after ``pos`` with the form of a chunk or a message index."""
    best = None
    for code in (b'\x06', b'\x07'):
        at = pos
        while True:
            at = mm.find(code, at + 1, end)
            if at < 0 or (best is not None and at >= best):
                break
            if (_chunk_form(mm, at, end) if code == b'\x06' else _index_form(mm, at, end)):
                best = at
                break
    return best


def _summary(mm, size: int, found: Scan, defs: _Definitions) -> int:
    """Read schemas, channels and statistics of an intact summary; returns its offset
    (``size`` when there is none to read)."""
    foot = size - len(MAGIC) - _RECORD.size - 20
    if foot < len(MAGIC) or bytes(mm[size - len(MAGIC):]) != MAGIC:
        return size
    op, n = _RECORD.unpack_from(mm, foot)
    (start,) = struct.unpack_from('<Q', mm, foot + _RECORD.size)
    if op != _FOOTER or n != 20 or not len(MAGIC) < start <= foot:
        return size
    try:
        for _, op, rec in _records(memoryview(mm)[start:foot]):
            if op in (_SCHEMA, _CHANNEL):
                defs.record(op, rec)
            elif op == _STATISTICS:
                (length,) = struct.unpack_from('<I', rec, 42)
                pairs = rec[46:46 + length]
                found.expected = {cid: count for cid, count in struct.iter_unpack('<HQ', pairs)}
    except (ValueError, struct.error, UnicodeDecodeError):
        found.expected = None            # a damaged summary: counts not to be trusted
    return start


def _chunk_messages(mm, form, defs: _Definitions, found: Scan, pos: int, held: list):
    """Messages of the chunk at ``pos``; the damage is noted, what reads is kept."""
    t0, t1, size, crc, records = form
    _, n = _RECORD.unpack_from(mm, pos)
    comp_len = records - pos - _RECORD.size - 40
    comp = bytes(mm[pos + _RECORD.size + 32:pos + _RECORD.size + 32 + comp_len])
    raw = mm[records:pos + _RECORD.size + n]
    try:
        if comp:
            from rosbags.rosbag2.storage_mcap import decompress
            raw = decompress(raw, comp.decode(), size, 0)
    except Exception:                                   # a damaged compressed stream
        found.damaged.append((pos, f'a {comp.decode()} chunk that does not decompress'))
        return []
    if crc and zlib.crc32(raw) != crc:
        found.damaged.append((pos, 'a chunk whose CRC does not match'))
        return []
    out = []
    try:
        for _, op, rec in _records(memoryview(raw)):
            if op == _MESSAGE:
                cid, _, log_time, _ = struct.unpack_from('<HIQQ', rec, 0)
                if not t0 <= log_time <= t1:
                    raise ValueError('a message time outside its chunk')
                (out if cid in defs.channels else held).append((cid, log_time, bytes(rec[22:])))
            elif op in (_SCHEMA, _CHANNEL):
                defs.record(op, rec)
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        found.damaged.append((pos, f'a chunk with damaged records ({exc}); '
                                   f'{len(out)} messages before them kept'))
    return out


def scan(path: Path, found: Scan) -> Iterator[tuple[Topic, int, bytes]]:
    """``(topic, log time ns, CDR bytes)`` of every message of ``path`` that reads, in file
    order (messages whose channel is defined only later come at the end); ``found`` is
    filled in, final once the iterator is exhausted."""
    size = path.stat().st_size
    if size == 0:
        return
    with path.open('rb') as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        yield from _walk(mm, size, found)


def _walk(mm, size: int, found: Scan) -> Iterator[tuple[Topic, int, bytes]]:
    defs = _Definitions(found)
    data_end = _summary(mm, size, found, defs)
    found.magic = bytes(mm[:len(MAGIC)]) == MAGIC
    if not found.magic:
        found.damaged.append((0, 'the magic at the start'))
    pos = min(len(MAGIC), size)
    held: list[tuple[int, int, bytes]] = []            # messages of channels not yet known
    chunk: Counter = Counter()                          # messages per channel, last chunk
    counted: set[int] = set()                           # its message indexes seen
    uncounted = False                                   # a damaged chunk, no index yet
    after_chunk = False                                 # in the indexes of a good chunk
    while pos < size:
        in_data = pos < data_end
        end = data_end if in_data else size
        if pos + _RECORD.size > end:
            found.tail += end - pos
            pos = end
            continue
        op, n = _RECORD.unpack_from(mm, pos)
        stop = pos + _RECORD.size + n
        form = _chunk_form(mm, pos, end) if op == _CHUNK else None
        fits = (op in (_DATA_OPS if in_data else _SUMMARY_OPS) and stop <= end
                and (op != _CHUNK or form is not None)
                and (op != _FOOTER or bytes(mm[stop:]) == MAGIC)
                and (op != _HEADER or pos == len(MAGIC)))
        if not fits:
            nxt = _next_record(mm, pos, end) if in_data else None
            if nxt is None:                             # nothing further: cut or damaged tail
                if op in _KNOWN and stop > size:
                    found.tail += end - pos
                else:
                    found.damaged.append((pos, f'{end - pos} bytes that are no record'
                                               + ('' if in_data else ' in the summary')))
                    found.damaged_bytes += end - pos
                found.unknown_loss |= in_data and (uncounted or not after_chunk)
                pos = end
                continue
            found.damaged.append((pos, f'{nxt - pos} bytes that are no record'))
            found.damaged_bytes += nxt - pos
            found.unknown_loss = True
            if not after_chunk:                         # the damage hid a chunk
                chunk, counted = Counter(), set()
            pos = nxt
            continue
        if op == _CHUNK:
            found.unknown_loss |= uncounted
            marks = len(found.damaged)
            batch = _chunk_messages(mm, form, defs, found, pos, held)
            uncounted = len(found.damaged) > marks
            if uncounted:
                found.damaged_bytes += stop - pos
            else:
                found.chunks += 1
            chunk, counted = Counter(cid for cid, _, _ in batch), set()
            for cid, t, data in batch:
                yield defs.channels[cid], t, data
        elif op == _MESSAGE_INDEX:
            cid, length = struct.unpack_from('<HI', mm, pos + _RECORD.size)
            if cid not in counted:
                found.lost[cid] += max(0, length // 16 - chunk[cid])
                counted.add(cid)
                uncounted = False
        elif op in (_SCHEMA, _CHANNEL, _MESSAGE) and in_data:
            try:
                if op == _MESSAGE:
                    cid, _, t, _ = struct.unpack_from('<HIQQ', mm, pos + _RECORD.size)
                    data = bytes(mm[pos + _RECORD.size + 22:stop])
                    if cid in defs.channels:
                        yield defs.channels[cid], t, data
                    else:
                        held.append((cid, t, data))
                else:
                    defs.record(op, mm[pos + _RECORD.size:stop])
            except (ValueError, struct.error, UnicodeDecodeError):
                found.damaged.append((pos, 'a damaged schema, channel or message record'))
                found.damaged_bytes += stop - pos
        elif op == _DATA_END:
            data_end = stop
        after_chunk = op in (_CHUNK, _MESSAGE_INDEX)
        pos = size if op == _FOOTER else stop
    found.unknown_loss |= uncounted
    for cid, t, data in held:
        if cid in defs.channels:
            yield defs.channels[cid], t, data
        else:
            found.lost[cid] += 1


def has_end_magic(path: Path) -> bool:
    """Whether the MCAP file ``path`` ends in the magic (it was closed)."""
    with path.open('rb') as f:
        f.seek(max(0, path.stat().st_size - len(MAGIC)))
        return f.read() == MAGIC
