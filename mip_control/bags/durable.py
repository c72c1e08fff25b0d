"""What a bag being written has on disk, and going back to it when the disk fails.

:class:`mip_control.bags.writer.BagWriter` takes a :class:`Mark` after every successful
flush: how far the storage file is on disk and what rosbags had counted by then. When a
write fails (the disk is full, an I/O error), :func:`restore` puts the rosbags writer back
to the last mark: the MCAP file is truncated to its last complete chunk, the SQLite 3
transaction is rolled back to its last commit, and the counts of the index and of
``metadata.yaml`` are those of what is on disk. The bag can then be closed with what it
holds (truncating frees the bytes of the lost tail, so the summary usually fits), or left
unclosed for :mod:`mip_control.bags.salvage`.

:class:`DurableFile` replaces the buffered file under rosbags' ``McapWriter``: it keeps
what rosbags writes in memory until :meth:`DurableFile.flush` puts it on disk, so that
the offset of the last complete flush is known exactly, and it fills in the CRC-32 of the
uncompressed records of every chunk (MCAP specification, Chunk record,
``uncompressed_crc``; rosbags writes 0, "not computed"), which lets a reader tell a
damaged chunk from a good one.

Uses the storage objects of rosbags 0.11 (``Writer.storage``, ``counts``,
``min_timestamp``, ``max_timestamp``; ``McapWriter.bio``, ``chunk``, ``chunks``,
``channel_stats``, ``message_start_time``, ``message_end_time``; ``Sqlite3Writer.conn``),
pinned in setup.py; test_faults_bags checks the behaviour.
"""
from __future__ import annotations

import errno
import os
import sqlite3
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO

__all__ = ['STORAGE_ERRORS', 'DurableFile', 'Mark', 'take_mark', 'restore', 'reason',
           'is_disk_full']

#: What a storage write raises when the disk fails.
STORAGE_ERRORS = (OSError, sqlite3.Error)
_RECORD = struct.Struct('<BQ')                 # opcode, content length
_CHUNK_HEAD = struct.Struct('<QQQI')           # start, end, uncompressed size, crc
_CHUNK = 0x06
_SQLITE_FULL = 13


class DurableFile:
    """The MCAP storage file: writes wait in memory until :meth:`flush` puts them on disk.

    ``durable`` is the file offset up to which everything is on disk; :meth:`tell` counts
    the bytes waiting too, as rosbags expects of a file. A failed :meth:`flush` leaves the
    file open; :meth:`truncate` cuts it back to an offset and forgets what was waiting.
    """

    def __init__(self, fd: int, offset: int):
        self.fd = fd
        self.durable = offset
        self._pending = bytearray()

    def write(self, data) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        return self.durable + len(self._pending)

    def flush(self) -> None:
        """Write what waits (chunk CRCs filled in) at ``durable``; OSError if the disk fails."""
        if not self._pending:
            return
        _fill_chunk_crcs(self._pending)
        data = bytes(self._pending)
        done = 0
        while done < len(data):
            n = os.pwrite(self.fd, data[done:], self.durable + done)
            if n <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            done += n
        self.durable += done
        self._pending.clear()

    def truncate(self, offset: int) -> None:
        """Forget what waits and cut the file at ``offset`` (frees the bytes past it)."""
        self._pending.clear()
        os.ftruncate(self.fd, offset)
        self.durable = offset

    def close(self) -> None:
        """Flush, then close the file (left open if the flush fails)."""
        if self.fd < 0:
            return
        self.flush()
        self.abandon()

    def abandon(self) -> None:
        """Close the file without writing what waits."""
        if self.fd >= 0:
            self._pending.clear()
            os.close(self.fd)
            self.fd = -1


def _fill_chunk_crcs(buf: bytearray) -> None:
    """Set the CRC-32 of uncompressed chunks whose CRC is 0 in ``buf`` (whole records)."""
    pos = 0
    while pos + _RECORD.size <= len(buf):
        op, n = _RECORD.unpack_from(buf, pos)
        content = pos + _RECORD.size
        if op == _CHUNK and n >= _CHUNK_HEAD.size + 4:
            _, _, size, crc = _CHUNK_HEAD.unpack_from(buf, content)
            (clen,) = struct.unpack_from('<I', buf, content + _CHUNK_HEAD.size)
            records = content + _CHUNK_HEAD.size + 4 + clen + 8
            if crc == 0 and clen == 0 and records + size <= len(buf):
                struct.pack_into('<I', buf, content + 24,
                                 zlib.crc32(memoryview(buf)[records:records + size]))
        pos = content + n


@dataclass
class Mark:
    """What was on disk after a successful flush (see :func:`take_mark`)."""

    offset: int = 0                                  # MCAP: bytes on disk
    chunks: int = 0                                  # MCAP: chunk index entries
    channel_stats: dict = field(default_factory=dict)
    start_time: int = 2**63 - 1                      # MCAP: message start/end times
    end_time: int = 0
    writer_counts: dict = field(default_factory=dict)    # rosbags Writer, per connection
    min_timestamp: int = 2**63 - 1
    max_timestamp: int = 0
    counts: dict = field(default_factory=dict)           # BagWriter, per topic


def take_mark(writer, counts: dict) -> Mark:
    """A :class:`Mark` of rosbags ``writer`` (just flushed) and the per-topic ``counts``."""
    store = writer.storage
    mark = Mark(writer_counts=dict(writer.counts), min_timestamp=writer.min_timestamp,
                max_timestamp=writer.max_timestamp, counts=dict(counts))
    if isinstance(getattr(store, 'bio', None), DurableFile):
        mark.offset = store.bio.durable
        mark.chunks = len(store.chunks)
        mark.channel_stats = dict(store.channel_stats)
        mark.start_time, mark.end_time = store.message_start_time, store.message_end_time
    return mark


def restore(writer, mark: Mark) -> None:
    """Put rosbags ``writer`` back to ``mark``: MCAP truncated, SQLite 3 rolled back.

    Topics added since the mark stay known (their counts are 0). Never raises for a storage
    error of the rollback (SQLite 3 may have rolled back on its own).
    """
    store = writer.storage
    writer.counts = {cid: mark.writer_counts.get(cid, 0) for cid in writer.counts}
    writer.min_timestamp, writer.max_timestamp = mark.min_timestamp, mark.max_timestamp
    if isinstance(getattr(store, 'bio', None), DurableFile):
        store.bio.truncate(mark.offset)
        store.chunk = type(store.chunk)(2**63 - 1, 0, BytesIO(), type(store.chunk.msgs)(list))
        del store.chunks[mark.chunks:]
        store.channel_stats = {cid: mark.channel_stats.get(cid, 0)
                               for cid in store.channel_stats}
        store.message_start_time, store.message_end_time = mark.start_time, mark.end_time
    else:
        try:
            store.conn.rollback()
        except sqlite3.Error:
            pass


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk (or the quota) is full."""
    if isinstance(exc, OSError):
        return exc.errno in (errno.ENOSPC, errno.EDQUOT)
    return getattr(exc, 'sqlite_errorcode', None) == _SQLITE_FULL or 'disk is full' in str(exc)


def reason(exc: BaseException) -> str:
    """``exc`` in a few words: 'the disk is full ([Errno 28] ...)', 'a write failed (...)'."""
    what = 'the disk is full' if is_disk_full(exc) else 'a write failed'
    return f'{what} ({exc})'
