"""Is a bag complete, and making a complete bag of one that is not (no rclpy).

A bag is complete when the normal reader (rosbags) reads ``metadata.yaml`` and every
message of its storage file, each message deserializes, and their number is the one
``metadata.yaml`` gives (:func:`incomplete`). Any other bag -- unclosed by a killed
recorder, cut short, damaged -- :func:`repair_bag` rewrites from what
:mod:`mip_control.bags.salvage` reads of it, as a new bag of the same storage.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from mip_control.bags.reader import BagError, read_metadata
from mip_control.bags.salvage import SalvageReport, needs_salvage, salvage_messages, storage_file
from mip_control.bags.writer import BagWriteError, BagWriter, typestore

__all__ = ['NoRoomError', 'incomplete', 'repair_bag', 'room_needed']

_STORAGE = {'.mcap': 'an MCAP file with its summary and footer',
            '.db3': 'a SQLite 3 database'}


class NoRoomError(OSError):
    """Not enough free space to write the repaired bag; ``str()`` is the line to show."""


def incomplete(bag_path: str | Path) -> str | None:
    """Why the bag is not complete (a few words), or ``None`` if it is.

    Raises
    ------
    BagError
        Not a bag directory.
    """
    from rosbags.highlevel import AnyReader
    bag = Path(bag_path)
    path = storage_file(bag)
    if not (bag / 'metadata.yaml').exists():
        return 'it has no metadata.yaml'
    if needs_salvage(bag):
        return 'its MCAP file has no footer'
    try:
        count = int(read_metadata(bag)['message_count'])
        n = 0
        with AnyReader([bag], default_typestore=typestore()) as reader:
            for conn, _, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                n += 1
    except Exception as exc:                     # any error of the reader is damage
        return f'it does not read ({type(exc).__name__}: {exc})'
    if n != count:
        return f'metadata.yaml gives {count} messages, {path.name} holds {n}'
    return None


def room_needed(bag_path: str | Path) -> int:
    """Bytes a repaired copy of the bag may take: its storage file, 5 % and 256 KiB more
    (the summary, ``metadata.yaml``, a SQLite 3 journal)."""
    size = storage_file(bag_path).stat().st_size
    return size + size // 20 + 2**18


def _check_room(bag: Path, where: Path, out_given: bool) -> None:
    need = room_needed(bag)
    free = shutil.disk_usage(where).free
    if free < need:
        raise NoRoomError(_no_room(bag, where, need, free, out_given))


def _no_room(bag, where, need, free, out_given) -> str:
    hint = ('give --out DIR on a disk with room' if not out_given else
            'give --out DIR on another disk')
    return (f'{bag}: no room to repair it in {where}: the repaired bag needs about '
            f'{need / 2**20:.1f} MB, {free / 2**20:.1f} MB are free; {hint} (the repaired '
            'bag is written there and the original left as it is)')


def repair_bag(bag_path: str | Path,
               out: str | Path | None = None) -> tuple[SalvageReport, Path | None, Path]:
    """Rewrite a bag that is not complete as a complete one (summary, footer,
    ``metadata.yaml``), from the messages that read.

    Without ``out`` the new bag takes the place of ``bag_path`` and the original is kept
    as ``<bag_path>.orig``; with ``out`` (a directory) the new bag is ``out/<name>`` and
    the original is left as it is. Returns the report, the path of the kept original
    (``None`` with ``out``) and the path of the repaired bag.

    Raises
    ------
    BagError
        The bag is complete already, ``.orig`` or ``out/<name>`` exists, or nothing of
        the bag can be read.
    NoRoomError
        The disk where the repaired bag goes has not enough free space (checked first,
        from :func:`room_needed`, and if writing fails all the same).
    """
    from rosbags.rosbag2.metadata import parse_qos
    bag = Path(bag_path)
    src = storage_file(bag)
    why = incomplete(bag)
    if why is None:
        raise BagError(f'{bag}: the bag is complete (metadata.yaml, {_STORAGE[src.suffix]}, '
                       'every message reads); nothing to repair')
    if out is None:
        keep, where = bag.with_name(bag.name + '.orig'), bag.parent
        if keep.exists():
            raise BagError(f'{keep} exists already; move it away to repair {bag} again, '
                           'or give --out DIR')
        dest, tmp = bag, bag.with_name(f'.{bag.name}.repair')
    else:
        where = Path(out)
        where.mkdir(parents=True, exist_ok=True)
        keep, dest = None, where / bag.name
        if dest.exists():
            raise BagError(f'{dest} exists already; give another --out DIR')
        tmp = where / f'.{bag.name}.repair'
    _check_room(bag, where, out is not None)
    shutil.rmtree(tmp, ignore_errors=True)
    report = SalvageReport(src)
    try:
        with BagWriter(tmp / bag.name, 'mcap' if src.suffix == '.mcap' else 'sqlite3') as new:
            for topic, t, data in salvage_messages(bag, report):
                if not new.has_topic(topic.name):
                    new.add_topic(topic.name, topic.msgtype,
                                  parse_qos(topic.offered_qos_profiles)
                                  if topic.offered_qos_profiles else ())
                new.write(topic.name, t, data)
            new.set_custom_data('mip_record.repaired', f'{why}: {report.line()}')
    except BagWriteError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise NoRoomError(_no_room(bag, where, room_needed(bag),
                                   shutil.disk_usage(where).free, out is not None)) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if keep is not None:
        bag.rename(keep)
    (tmp / bag.name).rename(dest)
    tmp.rmdir()
    return report, keep, dest
