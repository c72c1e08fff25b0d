"""A disk that fills up, for the tests: injected where the bag storages write.

MCAP: :class:`Device` stands in for ``os.pwrite`` and ``os.ftruncate``, the two calls
through which :class:`mip_control.bags.durable.DurableFile` reaches the disk: it has
``free`` bytes; a write past them puts what fits on disk, then fails with ``ENOSPC`` as a
full file system does, and a truncation gives the bytes back. SQLite 3: ``PRAGMA
max_page_count`` on the bag's connection; sqlite then answers ``SQLITE_FULL`` ("database
or disk is full"), as it does on a full disk.

``LAUNCHER`` runs ``mip`` in a subprocess with both in place (``MIP_TEST_FREE`` bytes,
``MIP_TEST_PAGES`` pages), for the tests of the command.
"""
from __future__ import annotations

import errno
import os
import sqlite3


class Device:
    """``free`` bytes of disk for the MCAP files written through ``os.pwrite``."""

    def __init__(self, free: int):
        self.free = free
        self.failures = 0
        self._pwrite, self._ftruncate = os.pwrite, os.ftruncate

    def pwrite(self, fd, data, offset):
        size = os.fstat(fd).st_size
        grows = max(0, offset + len(data) - size)
        if grows <= self.free:
            self.free -= grows
            return self._pwrite(fd, data, offset)
        fits = max(0, size + self.free - offset)
        if fits:
            self._pwrite(fd, bytes(data[:fits]), offset)
        self.free -= max(0, offset + fits - size)
        self.failures += 1
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def ftruncate(self, fd, length):
        size = os.fstat(fd).st_size
        self._ftruncate(fd, length)
        self.free += max(0, size - length)

    def install(self, monkeypatch) -> 'Device':
        monkeypatch.setattr(os, 'pwrite', self.pwrite)
        monkeypatch.setattr(os, 'ftruncate', self.ftruncate)
        return self


def limit_pages(bag_writer, pages: int) -> None:
    """At most ``pages`` database pages for the SQLite 3 file of an open BagWriter."""
    bag_writer._writer.storage.conn.execute(f'PRAGMA max_page_count = {int(pages)}')


def limited_connect(pages: int):
    """``sqlite3.connect`` whose connections to ``.db3`` files get ``pages`` pages at most."""
    connect = sqlite3.connect

    def wrapped(database, *args, **kwargs):
        conn = connect(database, *args, **kwargs)
        if str(database).endswith('.db3'):
            conn.execute(f'PRAGMA max_page_count = {int(pages)}')
        return conn
    return wrapped


LAUNCHER = '''
import os, sqlite3, sys
sys.path.insert(0, {test_dir!r})
import full_disk
device = full_disk.Device(int(os.environ['MIP_TEST_FREE']))
os.pwrite, os.ftruncate = device.pwrite, device.ftruncate
sqlite3.connect = full_disk.limited_connect(int(os.environ['MIP_TEST_PAGES']))
from mip_control.cli.main import main
sys.exit(main(sys.argv[1:]))
'''
