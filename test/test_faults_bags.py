"""Faults on bags: a SIGKILLed recorder, truncated files, bags without the needed topics,
bad durations, two bags in the same second."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from std_msgs.msg import String
from test_recorder import _spin_until, recording

from mip_control.bags import reader, writer
from mip_control.bags import salvage as S
from mip_control.cli.main import main

pytestmark = pytest.mark.faults
RATE = 200.0                     # Hz per topic published to the killed recorder


def _strings(n):
    out = []
    for k in range(n):
        m = String()
        m.data = f'message {k}'
        out.append(writer.serialize(m))
    return out


@pytest.mark.slow
@pytest.mark.parametrize('storage', writer.STORAGES)
def test_sigkill_loses_at_most_the_last_second(ros_context, domain_id, tmp_path, capsys,
                                               storage):
    with recording(ros_context, domain_id, tmp_path, storage,
                   ('odom', 'wheel_cmd')) as (proc, _, bag, pub, ex):
        sent = []                                   # (monotonic s, k) of each publication

        def tick():
            k = len(sent)
            pub.publish('odom', k)
            pub.publish('wheel_cmd', k)
            sent.append((time.monotonic(), k))
        pub.node.create_timer(1.0 / RATE, tick)
        _spin_until(ex, lambda: sent and sent[-1][0] - sent[0][0] >= 2.0, 30)
        t_kill = time.monotonic()
        proc.kill()
        proc.wait(10)
    assert not (Path(bag) / 'metadata.yaml').exists() and S.needs_salvage(bag)

    data, report = S.read_salvaged(bag, ['odom', 'wheel_cmd'])
    got = [int(v) for v in reader.odometry_arrays(data['odom'])['v']]
    assert got == list(range(len(got)))                      # a prefix, in order
    wheel = [int(v) for v in reader.wheel_command_arrays(data['wheel_cmd'])['left']]
    assert wheel == list(range(len(wheel)))
    lost_age = t_kill - sent[len(got)][0] if len(got) < len(sent) else 0.0
    with capsys.disabled():                      # the measured loss, in the test log
        print(f'\n{storage}: SIGKILL lost {len(sent) - len(got)} of {len(sent)} odom, the '
              f'oldest published {lost_age:.3f} s before the kill; {report.line()}')
    assert lost_age < 1.0                        # everything older than 1 s is in the bag
    assert len(got) > 0.5 * len(sent)

    assert main(['analyze', bag]) == 0           # salvages and says so in one line
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f'salvaged {report.messages} messages' in err[0], err

    assert main(['record', '--repair', bag]) == 0
    assert Path(bag + '.orig').is_dir()
    repaired = reader.read_topics(bag)                # rosbags AnyReader, metadata.yaml
    assert {t: len(v) for t, v in repaired.items()} == {t: len(v) for t, v in data.items()}
    assert [int(v) for v in reader.odometry_arrays(repaired['odom'])['v']] == got
    assert reader.read_metadata(bag)['message_count'] == report.messages
    assert main(['record', '--repair', bag]) == 2            # complete now: refused


def _chunked_bag(path, n=1000, per_chunk=100):
    """``n`` String messages on /chatter, one flush (one chunk) every ``per_chunk``."""
    with writer.BagWriter(path) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/String')
        for k, data in enumerate(_strings(n)):
            bag.write('/chatter', 10**9 + k, data)
            if k % per_chunk == per_chunk - 1:
                bag.flush()
    return S.storage_file(path)


def test_truncated_mcap_yields_its_complete_chunks(tmp_path):
    from rosbags.rosbag2.storage_mcap import McapReader
    mcap = _chunked_bag(tmp_path / 'full')
    index = McapReader(mcap)                       # the chunk offsets, from rosbags' index
    index.open()
    starts = [c.chunk_start_offset for c in index.chunks]
    index.close()
    assert len(starts) == 10
    size = mcap.stat().st_size
    mid = (starts[4] + starts[5]) // 2
    # cut at: inside chunk 4, the first byte of chunk 7, inside the footer
    for cut, messages, lost in ((mid, 400, mid - starts[4]), (starts[7], 700, 0),
                                (size - 10, 1000, 27)):
        bag = tmp_path / f'cut_{cut}'
        bag.mkdir()
        with mcap.open('rb') as f:
            (bag / 'cut.mcap').write_bytes(f.read(cut))
        data, report = S.read_salvaged(bag)
        assert [m.data for _, m in data['chatter']] == [f'message {k}' for k in range(messages)]
        assert (report.messages, report.lost_bytes, report.size) == (messages, lost, cut)
    # the repaired bag reads like any other, with the same messages
    assert main(['record', '--repair', str(tmp_path / f'cut_{mid}')]) == 0
    data = reader.read_topics(tmp_path / f'cut_{mid}')
    assert [t for t, _ in data['chatter']] == [10**9 + k for k in range(400)]


@pytest.mark.parametrize('storage', writer.STORAGES)
def test_flush_puts_every_message_on_disk(tmp_path, storage):
    """What BagWriter.flush relies on in rosbags' storage objects (pinned in setup.py)."""
    msgs = _strings(30)
    with writer.BagWriter(tmp_path / 'bag', storage) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/String')
        for k in range(20):
            bag.write('/chatter', k, msgs[k])
        bag.flush()
        for k in range(20, 30):
            bag.write('/chatter', k, msgs[k])          # not flushed: not yet on disk
        on_disk = [t for _, t, _ in S.salvage_messages(bag.path)]
    assert on_disk == list(range(20))
    assert [t for _, t, _ in S.salvage_messages(tmp_path / 'bag')] == list(range(30))


@pytest.mark.parametrize('topics', [['/chatter'], ['/cmd_vel']])
def test_analyze_names_the_missing_topics(tmp_path, capsys, topics):
    from geometry_msgs.msg import Twist
    with writer.BagWriter(tmp_path / 'bag') as bag:
        for t in topics:
            chatter = t == '/chatter'
            bag.add_topic(t, 'std_msgs/msg/String' if chatter else 'geometry_msgs/msg/Twist')
            bag.write(t, 1, _strings(1)[0] if chatter else writer.serialize(Twist()))
    assert main(['analyze', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'ground_truth/odom, odom or wheel_cmd' in err[0], err
    assert err[0].endswith(f'the bag has: {topics[0]}')


@pytest.mark.parametrize('value', ['-1', 'nan', 'inf', '0', 'x'])
@pytest.mark.parametrize('command', [['run'], ['record'], ['identify', '--experiment']])
def test_durations_must_be_finite_and_positive(capsys, command, value):
    with pytest.raises(SystemExit) as exc:
        main([*command, '--duration', value])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f'mip {command[0]}: error: argument --duration: ')


@pytest.mark.parametrize('step', [{'duration': float('nan')}, {'duration': -1.0},
                                  {'duration': float('inf')}, {'push': [float('nan'), 0, 0]},
                                  {'push': [0, float('inf'), 0]}])
def test_scenario_refuses_non_finite_values(tmp_path, capsys, step):
    import yaml
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump({'steps': [{'arm': True}, step]}))
    assert main(['run', '--scenario', str(path), '--no-record']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f'{path}: step 1: ' in err[0], err


def test_two_processes_in_the_same_second_name_two_bags(tmp_path):
    code = ('import sys, time; time.strftime = lambda *a: "20250101_000000"; '
            'from mip_control.bags.writer import new_bag_path; '
            'print(new_bag_path(sys.argv[1], "mip_record"))')
    names = [subprocess.run([sys.executable, '-c', code, str(tmp_path)], check=True,
                            capture_output=True, text=True).stdout.strip() for _ in range(2)]
    assert names[0] != names[1]
    assert all(Path(n).name.startswith('mip_record_20250101_000000_') for n in names)
