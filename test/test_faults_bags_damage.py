"""Faults on bags: damaged bags (bytes overwritten in the header, a chunk, the summary and
footer, metadata.yaml), with and without metadata.yaml, both storages. Salvage reads what
it can and names what it lost; mip analyze and mip record --repair never show a
traceback; a bag is called complete only when every message reads."""
from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_bag import _odom, _wheel

from mip_control.bags import reader, writer
from mip_control.bags import salvage as S
from mip_control.bags.repair import incomplete
from mip_control.cli.main import main

pytestmark = pytest.mark.faults
ROUNDS, PER_CHUNK = 240, 40               # odom + wheel_cmd each round; a flush every 40
PLACES = ('header', 'chunk', 'end', 'metadata')


def _t(k):
    return 10**9 + 5_000_000 * k


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    """A closed bag of each storage, and its messages {(topic, t): bytes}."""
    root = tmp_path_factory.mktemp('sources')
    out = {}
    for storage in writer.STORAGES:
        path = root / storage
        msgs = {}
        with writer.BagWriter(path, storage) as bag:
            bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
            bag.add_topic('/wheel_cmd', 'sensor_msgs/msg/JointState')
            for k in range(ROUNDS):
                for topic, m in (('/odom', _odom(_t(k), 0.01 * k, 0.0, v=0.1 * k)),
                                 ('/wheel_cmd', _wheel(_t(k), 1.0, float(k)))):
                    msgs[topic, _t(k)] = writer.serialize(m)
                    bag.write(topic, _t(k), msgs[topic, _t(k)])
                if k % PER_CHUNK == PER_CHUNK - 1:
                    bag.flush()
        out[storage] = (path, msgs)
    return out


def _damage(src: Path, dst: Path, place: str, seed: int, meta: bool, n: int = 200) -> None:
    """A copy of bag ``src`` with ``n`` bytes overwritten at random in ``place``."""
    shutil.copytree(src, dst)
    rng = random.Random(seed)
    target = dst / 'metadata.yaml' if place == 'metadata' else S.storage_file(dst)
    data = bytearray(target.read_bytes())
    size = len(data)
    page = size // 4096 // 2 * 4096                  # the start of a page in the middle
    lo, hi = {'header': (0, 1), 'chunk': (size // 4, 3 * size // 4 - n),
              'end': (size - 2048, size - n), 'metadata': (0, size - n),
              'page': (page, page + 1)}[place]
    start = rng.randrange(lo, hi)
    data[start:start + n] = bytes(rng.randrange(256) for _ in range(n))
    target.write_bytes(bytes(data))
    if not meta and place != 'metadata':
        (dst / 'metadata.yaml').unlink()


def _one_line(capsys) -> list[str]:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) <= 1 and not any('Traceback' in line for line in err), err
    return err


@pytest.mark.parametrize('seed', [1, 2])
@pytest.mark.parametrize('meta', [True, False], ids=['metadata', 'no-metadata'])
@pytest.mark.parametrize('place', PLACES)
@pytest.mark.parametrize('storage', writer.STORAGES)
def test_a_damaged_bag_gives_what_reads_and_names_the_loss(sources, tmp_path, capsys,
                                                           monkeypatch, storage, place,
                                                           meta, seed):
    from mip_control.cli import analyze
    monkeypatch.setattr(analyze, 'design_delay_margins', lambda cfg: None)  # not the point
    src, msgs = sources[storage]
    bag = tmp_path / 'bag'
    _damage(src, bag, place, seed, meta)
    per_topic = len(msgs) // 2
    try:
        data, report = S.read_salvaged(bag)
    except reader.BagError as exc:               # nothing readable: one clear line
        assert storage == 'sqlite3' and place == 'header', exc
        assert main(['analyze', str(bag)]) == 2 and len(_one_line(capsys)) == 1
        assert main(['record', '--repair', str(bag)]) == 2 and len(_one_line(capsys)) == 1
        return
    got = {(f'/{t}', t_ns) for t, items in data.items() for t_ns, _ in items}
    assert got <= set(msgs)
    salvaged = {t: len(v) for t, v in data.items()}
    assert report.messages == sum(salvaged.values())
    if storage == 'mcap':           # the chunk CRC: what is salvaged is what was written
        raw = {(t.name, t_ns): d for t, t_ns, d in S.salvage_messages(bag)}
        assert all(msgs[key] == d for key, d in raw.items())
        lost = {t: per_topic - salvaged.get(t.lstrip('/'), 0) for t in ('/odom', '/wheel_cmd')}
        assert all(n % PER_CHUNK == 0 for n in lost.values()), lost   # whole chunks
        if place in ('end', 'metadata'):
            assert lost == {'/odom': 0, '/wheel_cmd': 0}, report.line()
        elif place == 'header':
            assert lost == {'/odom': PER_CHUNK, '/wheel_cmd': PER_CHUNK}, report.line()
    if report.expected is not None:
        assert report.expected == {'/odom': per_topic, '/wheel_cmd': per_topic}
        for t in ('/odom', '/wheel_cmd'):
            assert report.lost.get(t, 0) == per_topic - salvaged.get(t.lstrip('/'), 0)
    if report.messages < len(msgs):
        assert report.damaged and 'lost' in report.line(), report.line()

    rc = main(['analyze', str(bag)])
    err = _one_line(capsys)
    assert rc == 0, err
    damaged_reader = err and 'the normal reader failed' in err[0]
    if err:
        assert f'salvaged {report.messages}' in err[0], err
    assert bool(err) == (not meta and place != 'metadata' or bool(damaged_reader))

    rc = main(['record', '--repair', str(bag), '--out', str(tmp_path / 'fixed')])
    err = _one_line(capsys)
    if rc == 2:                             # only when the normal reader reads all of it
        assert 'the bag is complete' in err[0] and (storage == 'mcap') == ('MCAP' in err[0])
        assert incomplete(bag) is None
    else:
        assert rc == 0, err
        fixed = tmp_path / 'fixed' / 'bag'
        assert incomplete(fixed) is None
        again = reader.read_topics(fixed)
        assert {t: len(v) for t, v in again.items()} == salvaged


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_complete_means_every_message_reads(sources, tmp_path, capsys, storage):
    src, msgs = sources[storage]
    assert main(['record', '--repair', str(src)]) == 2
    err = _one_line(capsys)[0]
    kind = 'an MCAP file with its summary and footer' if storage == 'mcap' else 'a SQLite 3'
    assert 'the bag is complete' in err and kind in err, err
    assert ('MCAP' in err) == (storage == 'mcap')
    bag = tmp_path / 'bag'         # metadata.yaml and footer; a chunk, a page damaged
    _damage(src, bag, 'chunk' if storage == 'mcap' else 'page', 3, True)
    assert incomplete(bag) is not None
    assert main(['record', '--repair', str(bag)]) == 0, capsys.readouterr().err
    assert 'lost' in capsys.readouterr().out
    assert incomplete(bag) is None and (tmp_path / 'bag.orig').is_dir()
    assert main(['record', '--repair', str(bag)]) == 2


SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)


@SETTINGS
@given(st.sampled_from(writer.STORAGES), st.floats(0, 1), st.integers(1, 600),
       st.integers(0, 2**32 - 1), st.booleans())
def test_salvage_never_raises_on_damaged_content(sources, tmp_path_factory, storage, where,
                                                 n, seed, meta):
    src, msgs = sources[storage]
    bag = tmp_path_factory.mktemp('h') / 'bag'
    shutil.copytree(src, bag)
    if not meta:
        (bag / 'metadata.yaml').unlink()
    path = S.storage_file(bag)
    data = bytearray(path.read_bytes())
    start = int(where * (len(data) - n))
    rng = random.Random(seed)
    data[start:start + n] = bytes(rng.randrange(256) for _ in range(n))
    path.write_bytes(bytes(data))
    try:
        out, report = S.read_salvaged(bag)
    except reader.BagError:
        assert storage == 'sqlite3'            # an MCAP file always has chunks to try
        return
    assert report.messages == sum(len(v) for v in out.values()) <= len(msgs)
    assert isinstance(report.line(), str) and '\n' not in report.line()
    if storage == 'mcap':
        assert all(msgs[t.name, t_ns] == d for t, t_ns, d in S.salvage_messages(bag))


def test_sqlite_rows_are_read_to_the_last_when_the_end_is_not_found(sources, tmp_path,
                                                                      monkeypatch):
    """max(id) unreadable (a damaged right edge of the table): ranges are read until eight
    in a row hold nothing; without metadata.yaml the count of the lost cannot be known then,
    and is said so."""
    src, msgs = sources['sqlite3']
    shutil.copytree(src, tmp_path / 'bag')
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    monkeypatch.setattr(S, '_top_id', lambda conn: None)
    data, report = S.read_salvaged(tmp_path / 'bag')
    assert sum(len(v) for v in data.values()) == len(msgs)
    assert report.lost_unknown and 'the end of the messages table (not found)' in report.line()
