"""Faults on bags: the disk fills up under a bag being written (BagWriter, ``mip record``,
``mip run``) and under its repair (``mip record --repair``). The full disk is injected where
the storages write (test/full_disk.py); by hand on a 2 MiB tmpfs the same happens."""
from __future__ import annotations

import os
import re
import sqlite3
import subprocess
import sys
from collections import namedtuple
from pathlib import Path

import pytest
from full_disk import LAUNCHER, Device, limit_pages
from test_bag import _odom
from test_recorder import Publisher, _read_until, _spin_until

from mip_control.bags import reader, writer
from mip_control.bags import salvage as S
from mip_control.cli.main import main

pytestmark = pytest.mark.faults
TEST_DIR = str(Path(__file__).resolve().parent)
PER_FLUSH = 50


def _t(k):
    return 10**9 + 5_000_000 * k


def _fill(bag, on_flush=None):
    """Odometry k = 0, 1, ... (v = k) with a flush every PER_FLUSH, until BagWriteError;
    returns it, the messages on disk at the last good flush and those written."""
    flushed = written = 0
    try:
        for k in range(100_000):
            bag.write('/odom', _t(k), writer.serialize(_odom(_t(k), 0.0, 0.0, v=float(k))))
            written = k + 1
            if written % PER_FLUSH == 0:
                bag.flush()
                flushed = written
                if on_flush is not None:
                    on_flush(bag, flushed)
    except writer.BagWriteError as exc:
        return exc, flushed, written
    raise AssertionError('the disk never filled up')


def _kept(path, closed):
    if closed:
        return reader.odometry_arrays(reader.read_topics(path)['odom'])['v']
    data, _ = S.read_salvaged(path)
    return reader.odometry_arrays(data['odom'])['v']


@pytest.mark.parametrize('storage', writer.STORAGES)
@pytest.mark.parametrize('room', ['some', 'none'])
def test_a_full_disk_keeps_what_the_last_flush_put_on_it(tmp_path, monkeypatch, capsys,
                                                          storage, room):
    """'some': the disk fills up in the middle of a flush (the bytes of the lost tail, freed
    again, leave room for the index); 'none': another process took the last byte."""
    device = Device(10**9).install(monkeypatch)
    path = tmp_path / 'bag'
    bag = writer.BagWriter(path, storage).open()
    bag.add_topic('/odom', 'nav_msgs/msg/Odometry')

    def full_after_four(bag, flushed):
        if flushed == 4 * PER_FLUSH:
            if storage == 'sqlite3':
                pages = bag._writer.storage.conn.execute('PRAGMA page_count').fetchone()[0]
                limit_pages(bag, pages + (3 if room == 'some' else 0))
            else:
                device.free = 20_000 if room == 'some' else 0
    if room == 'none' and storage == 'sqlite3':     # the database has room, metadata.yaml not
        real = Path.write_text

        def write_text(self, *a, **k):
            if self.name == 'metadata.yaml.tmp':
                raise OSError(28, os.strerror(28))
            return real(self, *a, **k)
        monkeypatch.setattr(Path, 'write_text', write_text)
    exc, flushed, written = _fill(bag, on_flush=full_after_four)
    assert flushed == 4 * PER_FLUSH and flushed <= written <= flushed + PER_FLUSH
    assert (exc.kept, exc.last_ns, exc.lost) == (flushed, _t(flushed - 1), written - flushed)
    assert exc.closed == (room == 'some')
    assert (path / 'metadata.yaml').exists() == exc.closed
    line = str(exc)
    assert '\n' not in line and 'the disk is full' in line
    assert f'kept {flushed} messages, up to bag time {_t(flushed - 1) * 1e-9:.3f} s' in line
    assert (f'lost the last {written - flushed} received' in line) == (written > flushed)
    assert not bag.is_open and bag.failure is exc
    with pytest.raises(writer.BagWriteError):
        bag.write('/odom', _t(10**6), b'')              # nothing more goes in
    bag.close()                                         # and closing again is quiet
    assert list(_kept(path, exc.closed)) == [float(k) for k in range(flushed)]
    if exc.closed:
        assert reader.read_metadata(path)['message_count'] == flushed
    monkeypatch.undo()
    assert main(['analyze', str(path)]) == 0
    capsys.readouterr()
    if not exc.closed:
        assert main(['record', '--repair', str(path)]) == 0
        assert reader.read_metadata(path)['message_count'] == flushed


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_no_room_for_a_new_bag_is_one_error(tmp_path, monkeypatch, storage):
    from full_disk import limited_connect
    real_open = Path.open

    class Full:                                  # an MCAP file whose first flush fails
        def __init__(self, f):
            self.f = f

        def __getattr__(self, name):
            return getattr(self.f, name)

        def flush(self):
            raise OSError(28, os.strerror(28))

    def opener(self, mode='r', *a, **k):
        f = real_open(self, mode, *a, **k)
        return Full(f) if self.suffix == '.mcap' and 'x' in mode else f
    monkeypatch.setattr(Path, 'open', opener)
    monkeypatch.setattr(sqlite3, 'connect', limited_connect(1))
    with pytest.raises(writer.BagWriteError) as exc:
        writer.BagWriter(tmp_path / 'bag', storage).open()
    assert str(exc.value).startswith(f'{tmp_path / "bag"}: cannot create the bag: the disk is '
                                     'full')
    assert not (tmp_path / 'bag').exists()


def _launch(args, domain_id, free, pages):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
               MIP_TEST_FREE=str(free), MIP_TEST_PAGES=str(pages))
    return subprocess.Popen([sys.executable, '-c', LAUNCHER.format(test_dir=TEST_DIR), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.slow
@pytest.mark.parametrize('storage', writer.STORAGES)
def test_mip_record_on_a_full_disk_stops_with_one_line(ros_context, domain_id, tmp_path,
                                                       capsys, storage):
    import selectors

    from mip_control.ros.lifecycle import make_executor
    proc = _launch(['record', '--out', str(tmp_path), '--storage', storage, '--topics',
                    'odom,wheel_cmd', '--no-use-sim-time'], domain_id, 600_000, 150)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    pub = Publisher(ros_context, ('odom', 'wheel_cmd'), depth=1000)
    ex = make_executor('single', ros_context)
    ex.add_node(pub.node)
    try:
        bag = _read_until(proc, sel, r'-> (\S+) \(', 30).group(1)
        assert _spin_until(ex, pub.matched, 20)
        sent = [0]

        def tick():
            pub.publish('odom', sent[0])
            pub.publish('wheel_cmd', sent[0])
            sent[0] += 1
        pub.node.create_timer(0.002, tick)
        _spin_until(ex, lambda: proc.poll() is not None, 60)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        ex.shutdown()
        pub.node.destroy_node()
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'mip record: error: {bag}: the disk is full')
    m = re.search(r'kept (\d+) messages, up to bag time (.+?) \(', lines[0])
    closed = lines[0].endswith('the bag is closed and reads as any other')
    if closed:
        data = reader.read_topics(bag)
    else:
        data, _ = S.read_salvaged(bag)
    t_rx = [t for msgs in data.values() for t, _ in msgs]
    assert int(m.group(1)) == len(t_rx) > 0
    assert m.group(2) == writer.format_bag_time(max(t_rx))
    got = [int(v) for v in reader.odometry_arrays(data['odom'])['v']]
    assert got == list(range(len(got))) and sent[0] > len(got)      # a prefix, in order
    with capsys.disabled():
        print(f'\n{storage}: full disk after {len(t_rx)} messages kept of {2 * sent[0]} '
              f"sent; {'closed' if closed else 'left unclosed'}")
    assert main(['analyze', bag]) == 0


@pytest.mark.slow
def test_mip_run_on_a_full_disk_goes_on_without_recording(domain_id, tmp_path):
    # real time: a flush (0.5 s) holds about 260 kB, the disk takes about 1.1 s of the run
    proc = _launch(['run', '--out', str(tmp_path), '--duration', '3', '--rtf', '1'], domain_id,
                   600_000, 50)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 1, err
    mine = [line for line in err.splitlines() if line.startswith('mip run')]
    assert len(mine) == 1 and 'Traceback' not in err, err
    assert 'the disk is full' in mine[0] and mine[0].endswith('the run goes on without recording')
    bag = re.search(r'bag:  (\S+) \((\d+) messages kept before the disk failed', out)
    assert re.search(r'sim time\s+3\.0\d+ s', out), out               # the whole run
    # closed when the index still fitted, else unclosed (which of the two depends on where
    # in a flush the disk runs out, so on the load of the machine)
    if 'the bag is closed and reads as any other' in mine[0]:
        data = reader.read_topics(bag.group(1))
    else:
        assert 'the bag is left unclosed (no room for its index)' in mine[0], mine[0]
        data, _ = S.read_salvaged(bag.group(1))
    assert sum(len(v) for v in data.values()) == int(bag.group(2)) > 0
    last = max(t for msgs in data.values() for t, _ in msgs) * 1e-9
    assert 0 < last < 2.0                                            # stopped recording
    assert f'up to bag time {last:.3f} s' in mine[0]


def _unclosed(tmp_path, storage, n=400):
    """A bag as a SIGKILL leaves it: flushed every 100 messages, never closed."""
    path = tmp_path / 'bag'
    bag = writer.BagWriter(path, storage).open()
    bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
    for k in range(n):
        bag.write('/odom', _t(k), writer.serialize(_odom(_t(k), 0.0, 0.0, v=float(k))))
        if k % 100 == 99:
            bag.flush()
    return path


Usage = namedtuple('Usage', 'total used free')


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_repair_without_room_names_the_room_and_out(tmp_path, monkeypatch, capsys, storage):
    from mip_control.bags import repair
    bag = _unclosed(tmp_path, storage)
    before = sorted(p.name for p in tmp_path.iterdir())
    other = tmp_path / 'other'
    monkeypatch.setattr(repair.shutil, 'disk_usage', lambda p: Usage(
        10**9, 0, 10**9 if Path(p) == other else 1000))
    need = repair.room_needed(bag)
    assert main(['record', '--repair', str(bag)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f'needs about {need / 2**20:.1f} MB, 0.0 MB are free' in err[0]
    assert 'give --out DIR on a disk with room' in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before      # nothing touched
    assert main(['record', '--repair', str(bag), '--out', str(other)]) == 0
    assert 'the original left as it is' in capsys.readouterr().out
    assert not (tmp_path / 'bag.orig').exists() and not (bag / 'metadata.yaml').exists()
    v = reader.odometry_arrays(reader.read_topics(other / 'bag')['odom'])['v']
    assert list(v) == [float(k) for k in range(400)]


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_repair_that_fills_the_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch,
                                                                   capsys, storage):
    from full_disk import limited_connect
    bag = _unclosed(tmp_path, storage)
    before = sorted(p.name for p in tmp_path.iterdir())
    Device(60_000).install(monkeypatch)
    monkeypatch.setattr(sqlite3, 'connect', limited_connect(12))
    assert main(['record', '--repair', str(bag)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'no room to repair it in' in err[0] and '--out DIR' in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before      # no .orig, no leftovers


def test_time_of_a_wall_clock_bag_is_a_date():
    assert writer.format_bag_time(1_797_881_670_331_000_000) == '2026-12-21 19:34:30.331 UTC'
    assert writer.format_bag_time(12_345_678_901) == '12.346 s'
