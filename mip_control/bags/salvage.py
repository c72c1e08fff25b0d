"""Bags that were never closed, or are damaged: read what is on disk (no rclpy).

A recorder killed by SIGKILL leaves no ``metadata.yaml``, and an MCAP file without its
summary and footer, which rosbags and ``ros2 bag`` refuse. What is on disk is still
usable: :meth:`mip_control.bags.writer.BagWriter.flush` closes an MCAP chunk or commits
the SQLite 3 transaction twice a second while recording. A bag damaged on disk (bytes
overwritten anywhere) is read the same way, whether or not it has ``metadata.yaml``.

MCAP: :func:`mip_control.bags.mcap_scan.scan` walks the records, keeps the messages of
every chunk that reads (its CRC, when the writer computed one, matches) and skips and
describes what does not. SQLite 3: the ``.db3`` is read directly (``topics`` and
``messages`` tables; opening it rolls back the transaction a killed writer had not
committed), in ranges of row ids; a range sqlite cannot read (a damaged page) is split
until the rows that do not read are found, and skipped.

Both: every message is deserialized (rosbags typestore) and one that does not is skipped.
What was lost is counted per topic where the bag says how many it held (``metadata.yaml``,
the MCAP Statistics record, or the Message Index records of a damaged chunk), and the
damaged places are named (:class:`SalvageReport`). Damaged content never raises; only a
bag of which nothing can be read gives a :class:`BagError`.
"""
from __future__ import annotations

import sqlite3
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from mip_control.bags import mcap_scan
from mip_control.bags.mcap_scan import Topic
from mip_control.bags.reader import BagError, read_metadata, relative_name
from mip_control.bags.writer import typestore

__all__ = ['Topic', 'SalvageReport', 'storage_file', 'needs_salvage', 'salvage_messages',
           'read_salvaged']

MAGIC = mcap_scan.MAGIC
_BATCH = 512                         # SQLite 3 rows read at once
_UNKNOWN = '(topic unknown)'
_SHOWN = 3                           # damaged places named in the line


@dataclass
class SalvageReport:
    """What :func:`salvage_messages` recovered from ``storage_file``.

    ``lost_bytes`` counts the bytes of an MCAP file that were not read: at the end, no
    complete record (``tail``), plus the damaged ones; ``None`` for SQLite 3, where the
    uncommitted transaction is rolled back and its size is unknown. ``topics``: messages
    salvaged per topic; ``expected``: per topic, what the bag says it held (``None`` when
    it does not say); ``lost``: messages known lost per topic; ``lost_unknown``: some
    were lost that nobody counted; ``damaged``: the damaged places, in words.
    """

    storage_file: Path
    size: int = 0
    messages: int = 0
    chunks: int = 0
    lost_bytes: int | None = 0
    tail: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    expected: dict[str, int] | None = None
    lost: dict[str, int] = field(default_factory=dict)
    lost_unknown: bool = False
    damaged: list[str] = field(default_factory=list)
    undecodable: Counter = field(default_factory=Counter)

    def line(self) -> str:
        """One line for the user: what was salvaged and what was lost."""
        name = self.storage_file.name
        of = f' of {sum(self.expected.values())}' if self.expected else ''
        out = f'salvaged {self.messages}{of} messages '
        if self.lost_bytes is None:
            out += f'from the committed transactions of {name}'
            if not self.expected and not self.damaged:
                out += ' (what came after the last commit is lost)'
        else:
            out += f'in {self.chunks} complete chunks of {name}'
        if self.damaged:
            more = len(self.damaged) - _SHOWN
            out += (f'; skipped {len(self.damaged)} damaged place(s): '
                    + '; '.join(self.damaged[:_SHOWN]) + (f'; {more} more' if more > 0 else ''))
        lost = {t: n for t, n in self.lost.items() if n}
        if lost or self.lost_unknown:
            named = ', '.join(f'{t} {n}' for t, n in sorted(lost.items()))
            out += '; lost ' + (named + (' and an unknown number more' if self.lost_unknown
                                         else '') if named else 'an unknown number of messages')
        if self.lost_bytes is not None:
            where = 'at the end ' if self.lost_bytes == self.tail else ''
            out += f'; {self.lost_bytes} of {self.size} bytes {where}lost'
        return out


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
    """True for a bag directory without ``metadata.yaml`` or whose MCAP has no end magic
    (a bag that has both may still be damaged: the normal reader finds out)."""
    bag = Path(bag_path)
    try:
        path = storage_file(bag)
    except BagError:
        return False                 # not for us: the normal reader says what is wrong
    if not (bag / 'metadata.yaml').exists():
        return True
    return path.suffix == '.mcap' and not mcap_scan.has_end_magic(path)


def _mcap_messages(path: Path, report: SalvageReport) -> Iterator[tuple[Topic, int, bytes]]:
    found = mcap_scan.Scan()
    yield from mcap_scan.scan(path, found)
    report.chunks, report.tail = found.chunks, found.tail
    report.lost_bytes = found.tail + found.damaged_bytes
    report.damaged += [f'{what} at byte {at}' for at, what in found.damaged]
    names = {cid: c.name for cid, c in found.channels.items()}
    for cid, n in found.lost.items():
        name = names.get(cid, f'channel {cid}')
        report.lost[name] = report.lost.get(name, 0) + n
    report.lost_unknown |= found.unknown_loss
    if found.expected is not None and all(cid in names for cid in found.expected):
        report.expected = {names[cid]: n for cid, n in found.expected.items()}
    if not found.magic and not found.chunks and not report.messages:
        raise BagError(f'{path}: not an MCAP file (no magic at the start, no chunk read)')


def _sqlite_topics(conn) -> dict[int, Topic]:
    cols = {row[1] for row in conn.execute('PRAGMA table_info(topics)')}
    qos = 'offered_qos_profiles' if 'offered_qos_profiles' in cols else "''"
    topics = {}
    for tid, name, msgtype, q in conn.execute(f'SELECT id, name, type, {qos} FROM topics'):
        if isinstance(tid, int) and isinstance(name, str) and isinstance(msgtype, str):
            topics[tid] = Topic(name, msgtype, q if isinstance(q, str) else '')
    return topics


def _top_id(conn) -> int | None:
    for query in ('SELECT max(id) FROM messages',
                  'SELECT max(id) FROM messages INDEXED BY timestamp_idx'):
        try:
            (top,) = conn.execute(query).fetchone()
            return top if isinstance(top, int) else 0
        except sqlite3.DatabaseError:
            continue
    return None


def _rows(conn, lo: int, hi: int, bad: list[int]) -> list[tuple]:
    """Rows ``lo <= id < hi``; the ids sqlite cannot read go to ``bad``."""
    try:
        return conn.execute('SELECT id, topic_id, timestamp, data FROM messages '
                            'WHERE id >= ? AND id < ? ORDER BY id', (lo, hi)).fetchall()
    except sqlite3.DatabaseError:
        if hi - lo == 1:
            bad.append(lo)
            return []
        mid = (lo + hi) // 2
        return _rows(conn, lo, mid, bad) + _rows(conn, mid, hi, bad)


def _ranges(ids: list[int]) -> str:
    runs, start = [], None
    for k, i in enumerate(ids):
        if start is None:
            start = i
        if k + 1 == len(ids) or ids[k + 1] != i + 1:
            runs.append(f'{start}' if start == i else f'{start}-{i}')
            start = None
    return ', '.join(runs[:_SHOWN]) + (' ...' if len(runs) > _SHOWN else '')


def _sqlite_messages(path: Path, report: SalvageReport) -> Iterator[tuple[Topic, int, bytes]]:
    report.lost_bytes = None
    conn = sqlite3.connect(path)        # read-write: a hot journal is rolled back
    try:
        try:
            conn.execute('PRAGMA cell_size_check = ON')
            topics = _sqlite_topics(conn)
            top = _top_id(conn)
        except sqlite3.DatabaseError as exc:
            raise BagError(f'{path}: nothing readable: sqlite cannot read its tables '
                           f'({exc})') from None
        bad: list[int] = []                             # ids sqlite cannot read
        odd: list[int] = []                             # ids of rows that are no message
        gone: list[int] = []                            # ids below the top that are missing
        lo, last, misses = 1, 0, 0
        while top is None or lo <= top:
            before = len(bad)
            rows = _rows(conn, lo, lo + _BATCH, bad)
            if top is None:                  # the end unknown: 8 ranges without a row end it
                misses = 0 if rows else misses + 1
                last = rows[-1][0] if rows else last
                if misses == 8 or (not rows and len(bad) == before):
                    del bad[next((k for k, i in enumerate(bad) if i > last), len(bad)):]
                    break
            else:
                gone += sorted(set(range(lo, min(lo + _BATCH, top + 1))) - set(bad[before:])
                               - {row[0] for row in rows})
            lo += _BATCH
            for row_id, tid, t, data in rows:
                if tid in topics and isinstance(t, int) and isinstance(data, bytes):
                    yield topics[tid], t, data
                else:
                    odd.append(row_id)
                    name = topics[tid].name if tid in topics else _UNKNOWN
                    report.lost[name] = report.lost.get(name, 0) + 1
        if bad:
            report.damaged.append(f'{len(bad)} rows sqlite cannot read (ids {_ranges(bad)})')
            report.lost[_UNKNOWN] = report.lost.get(_UNKNOWN, 0) + len(bad)
        if odd:
            report.damaged.append(f'{len(odd)} rows that are no message (ids {_ranges(odd)})')
        if gone:
            report.damaged.append(f'{len(gone)} rows missing (ids {_ranges(gone)})')
            report.lost[_UNKNOWN] = report.lost.get(_UNKNOWN, 0) + len(gone)
        if top is None:
            report.lost_unknown = True
            report.damaged.append('the end of the messages table (not found)')
    except sqlite3.DatabaseError as exc:          # a safety net: _rows takes what fails
        report.damaged.append(f'the database stopped reading ({exc})')
        report.lost_unknown = True
    finally:
        conn.close()


def _expected_from_metadata(bag: Path, report: SalvageReport) -> None:
    if not (bag / 'metadata.yaml').exists():
        return
    try:
        meta = read_metadata(bag)
        counts = {t['topic_metadata']['name']: int(t['message_count'])
                  for t in meta['topics_with_message_count']}
    except (BagError, KeyError, TypeError, ValueError, AttributeError):
        report.damaged.append('metadata.yaml (does not read)')
        return
    if report.expected is None:
        report.expected = counts


def _finish(report: SalvageReport) -> None:
    """Losses per topic: from what the bag says it held, else from what was counted."""
    for name, n in report.undecodable.items():
        report.damaged.append(f'{n} {name} messages that do not deserialize')
    if report.expected is not None:
        report.lost = {t: max(0, n - report.topics.get(t, 0))
                       for t, n in report.expected.items()}
        report.lost_unknown = False
    else:
        for name, n in report.undecodable.items():
            report.lost[name] = report.lost.get(name, 0) + n


def _salvage(bag_path, report: SalvageReport | None) -> Iterator[tuple[Topic, int, bytes, object]]:
    path = storage_file(bag_path)
    if report is None:
        report = SalvageReport(path)
    report.size = path.stat().st_size
    store = typestore()
    reader = _mcap_messages if path.suffix == '.mcap' else _sqlite_messages
    for topic, t, data in reader(path, report):
        msg = None
        if topic.msgtype in store.types:
            try:
                msg = store.deserialize_cdr(data, topic.msgtype)
            except Exception:                     # damaged CDR: any error of the decoder
                report.undecodable[topic.name] += 1
                continue
        report.messages += 1
        report.topics[topic.name] = report.topics.get(topic.name, 0) + 1
        yield topic, t, data, msg
    _expected_from_metadata(Path(bag_path), report)
    _finish(report)


def salvage_messages(bag_path: str | Path,
                     report: SalvageReport | None = None) -> Iterator[tuple[Topic, int, bytes]]:
    """``(topic, bag timestamp ns, CDR bytes)`` of every message that reads, in file order
    (a message whose type the typestore knows is checked by deserializing it).

    ``report`` (a :class:`SalvageReport` of :func:`storage_file`) is filled in as the
    messages are read; its totals are final once the iterator is exhausted.

    Raises
    ------
    BagError
        Not a bag directory, or nothing of it can be read.
    """
    for topic, t, data, _ in _salvage(bag_path, report):
        yield topic, t, data


def read_salvaged(bag_path: str | Path, topics: Iterable[str] | None = None,
                  namespace: str = '') -> tuple[dict[str, list[tuple[int, object]]],
                                                SalvageReport]:
    """:func:`mip_control.bags.reader.read_topics` for a bag that was not closed, or is
    damaged.

    Returns the same ``{relative topic: [(t_ns, message), ...]}`` (each list in time
    order; topics of types the typestore does not know are left out) and the
    :class:`SalvageReport`.
    """
    wanted = None if topics is None else {t.lstrip('/') for t in topics}
    out: dict[str, list] = {t: [] for t in wanted or ()}
    report = SalvageReport(storage_file(bag_path))
    for topic, t, _, msg in _salvage(bag_path, report):
        rel = relative_name(topic.name, namespace)
        if msg is not None and rel is not None and (wanted is None or rel in wanted):
            out.setdefault(rel, []).append((t, msg))
    for msgs in out.values():
        msgs.sort(key=lambda m: m[0])                     # stable: file order at equal t
    return out, report
