"""The Foxglove live view: its pure parts, then a WebSocket client against a running graph.

The client (``test/foxglove_client.py``, on ``websockets``) connects on loopback, reads
the advertised channels and schemas, subscribes, decodes the messages (protobuf with the
advertised descriptors, JSON) and checks them against the ground truth the graph logged;
it publishes bad input, then a Twist on ``cmd_vel``, and calls the services.
"""
from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import websockets
from foxglove_client import FoxgloveClient

from mip_control.conventions import yaw_pitch
from mip_control.view.foxglove_view import (
    CHANNELS,
    SERVICES,
    ClientInputError,
    is_loopback,
    parse_twist,
)
from mip_control.view.geometry import RobotGeometry

# -- pure parts -----------------------------------------------------------------------------

def test_without_foxglove_sdk_the_view_says_so_in_one_line(monkeypatch, capsys):
    import argparse
    import builtins

    from mip_control.cli.live import view_node
    from mip_control.config import load_config
    real_import = builtins.__import__

    def no_foxglove(name, *args, **kwargs):
        if name.split('.')[0] == 'foxglove':
            raise ModuleNotFoundError("No module named 'foxglove'", name='foxglove')
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', no_foxglove)
    for name in [m for m in sys.modules if m.split('.')[0] == 'foxglove'
                 or m in ('mip_control.ros.view_node', 'mip_control.view.foxglove_view')]:
        monkeypatch.delitem(sys.modules, name)
    args = argparse.Namespace(foxglove_host='127.0.0.1', foxglove_port=0)
    assert view_node(args, load_config('mip.yaml')) is None
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "pip install 'mip_balance[view]'" in lines[0]
    assert 'foxglove-sdk' in lines[0] and not captured.out


def test_parse_twist_reads_what_the_teleop_panel_sends():
    msg = {'linear': {'x': 0.4, 'y': 0.0, 'z': 0.0}, 'angular': {'x': 0, 'y': 0, 'z': -1}}
    assert parse_twist(json.dumps(msg).encode()) == (0.4, -1.0)
    assert parse_twist(b'{"angular": {"z": 0.5}}') == (0.0, 0.5)     # missing fields are 0


@pytest.mark.parametrize('data, words', [
    (b'not json', 'not a JSON'), (b'[1, 2]', 'JSON object'), (b'\xff\xfe', 'not a JSON'),
    (b'{"linear": {"x": "fast"}}', 'linear.x'), (b'{"linear": {"x": NaN}}', 'finite'),
    (b'{"angular": 3}', 'angular.z'), (b'{"linear": {"x": true}}', 'linear.x')])
def test_parse_twist_refuses_with_the_reason(data, words):
    with pytest.raises(ClientInputError, match=words):
        parse_twist(data)


def test_loopback_hosts():
    assert all(map(is_loopback, ('127.0.0.1', '127.3.2.1', '::1', 'localhost')))
    assert not any(map(is_loopback, ('0.0.0.0', '192.168.1.5', '::', 'robot.local')))


def test_layout_file_is_the_generated_one(repo_root):
    from mip_control.view.layout import layout_json
    committed = (repo_root / 'config' / 'foxglove_layout.json').read_text()
    assert committed == layout_json(), 'run: mip view --layout config/foxglove_layout.json'
    panels = json.dumps(json.loads(committed))
    for kind in ('"ThreeDee"', '"Plot"', '"Teleop"', '"ServiceCall"', '"StateTransitions"'):
        assert kind in panels
    for topic in CHANNELS:
        if topic != '/tf':                     # the 3D panel takes every transform
            assert f'"{topic}' in panels, topic


@pytest.mark.slow
def test_the_view_is_not_imported_when_off():
    code = ('import sys; from mip_control.cli.main import build_parser; '
            "build_parser().parse_args(['run']); import mip_control.cli.run; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'foxglove' "
            "or m.startswith('mip_control.view')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]'


# -- against a running graph ----------------------------------------------------------------

@pytest.fixture
def graph(ros_context, repo_root):
    """The four nodes (lockstep), a logger that arms and never commands, and the view."""
    from mip_control.config import load_config
    from mip_control.ros.director import Director
    from mip_control.ros.graph import build_nodes
    from mip_control.ros.lifecycle import RosSession
    from mip_control.ros.view_node import ViewNode
    from mip_control.scenario import Scenario

    config = load_config(repo_root / 'config' / 'mip.yaml')
    model = config.model()
    geometry = RobotGeometry.from_model(model)
    with RosSession(context=ros_context, signals=False) as ros:
        ros.add(*build_nodes(config, context=ros_context, lockstep=True))
        director = Director(Scenario([{'arm': True}, {'duration': 60.0}]), cmd_until=0.0,
                            start_plant=True, context=ros_context)
        view = ViewNode({'geometry': geometry, 'limit': model.input_limit,
                         'unit': model.input_unit, 'port': 0}, context=ros_context)
        ros.add(director, view)
        yield ros, director, view, geometry


def _spin(ros, director, until, check=None):
    ros.spin_until(lambda: director.sim_time >= until, wall_timeout=60, check=check)


def _truth_by_stamp(director):
    return {round(row[0] * 1e9): row for row in director.log['truth']}


@pytest.mark.slow
def test_a_client_sees_the_robot_and_drives_it(graph):
    ros, director, view, geometry = graph
    client = FoxgloveClient(f'ws://127.0.0.1:{view.view.port}')
    try:
        client.wait(lambda: set(CHANNELS) <= set(client.channels) and
                    set(SERVICES) <= set(client.services), what='advertisements')
        assert {'clientPublish', 'services'} <= set(client.server_info['capabilities'])
        assert 'json' in client.server_info['supportedEncodings']
        ch = client.channels
        assert (ch['/tf']['schemaName'], ch['/tf']['encoding']) == ('foxglove.FrameTransforms',
                                                                    'protobuf')
        assert ch['/scene']['schemaName'] == 'foxglove.SceneUpdate'
        schema = json.loads(ch['/signals']['schema'])['properties']
        assert ch['/signals']['encoding'] == 'json'
        assert ch['/signals']['schemaName'] == 'mip_balance.Signals'     # not a hash
        assert {'speed', 'effective_speed', 'effective_yaw_rate'} <= set(
            schema['cmd_vel']['properties'])
        assert {'truth', 'estimate', 'cmd_vel', 'wheel_cmd', 'safety'} <= set(schema)
        assert {'pitch', 'speed', 'yaw_rate'} <= set(schema['truth']['properties'])
        client.subscribe('/tf', '/scene', '/signals')
        wall0 = time.monotonic()
        # 2 s of sim time, and long enough in wall time for the throttled channels (30 and
        # 60 per wall second) to carry more than a dozen messages at any loop speed
        _spin(ros, director, 2.0)
        ros.spin_until(lambda: min(len(client.messages.get(c, ())) for c in
                                   ('/tf', '/signals')) >= 15, wall_timeout=30)
        wall = time.monotonic() - wall0
        _check_stream(client, director, geometry, wall)
        _bad_input_is_answered_and_ignored(client, ros, director)
        _drive(client, ros, director, view)
        _services(client, ros, director)
    finally:
        client.close()


def _check_stream(client, director, geometry, wall):
    truth = _truth_by_stamp(director)
    # the scene: entities sized from the params file
    scene = client.decoder('/scene')(client.messages['/scene'][0][1])
    body = next(e for e in scene.entities if e.id == 'body')
    assert body.frame_id == 'base_link' and body.frame_locked
    size = body.cubes[0].size
    np.testing.assert_allclose([size.x, size.y, size.z], geometry.body_size)
    assert size.z == pytest.approx(2 * 0.152)           # 2 L, Table 4.1
    assert {e.id for e in scene.entities} == {'body', 'left_wheel', 'right_wheel', 'estimate',
                                              'ground'}
    # the transforms: the pitch in the scene is the ground truth's, >= 1 s of them
    decode = client.decoder('/tf')
    stamps, with_estimate = [], 0
    for log_time, payload in client.messages['/tf']:
        tfs = {t.child_frame_id: t for t in decode(payload).transforms}
        base = tfs['base_link']
        t_ns = base.timestamp.seconds * 1_000_000_000 + base.timestamp.nanos
        assert t_ns == log_time
        if t_ns == 0 and t_ns not in truth:
            continue                     # the paused plant's offers at t = 0, before the log
        stamps.append(t_ns)
        row = truth[t_ns]                                  # (t, v, phi, delta, yaw_rate, X, Y)
        q = base.rotation
        yaw, pitch = yaw_pitch(q.x, q.y, q.z, q.w)
        assert pitch == pytest.approx(row[2], abs=1e-12)
        assert yaw == pytest.approx(row[3], abs=1e-12)
        assert (base.translation.x, base.translation.y) == pytest.approx(row[5:7], abs=1e-12)
        assert base.translation.z == pytest.approx(geometry.wheel_radius)
        assert tfs['left_wheel'].translation.y == pytest.approx(geometry.track / 2)
        assert tfs['right_wheel'].translation.y == pytest.approx(-geometry.track / 2)
        if 'base_link_estimate' in tfs:                     # once an odom has arrived
            assert tfs['base_link_estimate'].parent_frame_id == 'odom'
            with_estimate += 1
    assert (stamps[-1] - stamps[0]) * 1e-9 >= 1.0 and with_estimate >= len(stamps) - 2 > 10
    assert len(stamps) <= 30 * wall + 2                     # throttled to 30 per wall second
    # the signals: samples as the truth has them, at most 60 per wall second
    rows = [json.loads(p) | {'t': t} for t, p in client.messages['/signals']
            if t in truth]                # (not the paused plant's offers at t = 0)
    assert (rows[-1]['t'] - rows[0]['t']) * 1e-9 >= 1.0
    assert 10 < len(rows) <= 60 * wall + 2
    for r in rows:
        assert r['truth']['pitch'] == truth[r['t']][2] and r['truth']['speed'] == truth[r['t']][1]
    for r in rows[2:]:                                     # once an odom has arrived
        assert abs(r['estimate']['pitch'] - r['truth']['pitch']) < 0.01
    last = rows[-1]
    assert (last['wheel_cmd']['limit'], last['wheel_cmd']['limit_negative'],
            last['wheel_cmd']['unit']) == (12.0, -12.0, 'V')
    assert last['safety']['state'] == 'armed' and last['safety']['armed'] == 1.0


def _bad_input_is_answered_and_ignored(client, ros, director):
    n = len(client.statuses)
    client.send_text('{this is not json')
    client.send_text(json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 99,
                                                                        'channelId': 4242}]}))
    client.publish(77, b'{"linear": {"x": 1.0}}')                  # never advertised
    client.advertise(5, '/plant_sim/reset', 'geometry_msgs/Twist')  # not cmd_vel
    client.publish(5, b'{"linear": {"x": 1.0}}')
    client.advertise(6, '/cmd_vel', 'std_msgs/String')             # wrong schema
    client.publish(6, b'{"data": "go"}')
    client.advertise(7, '/cmd_vel', 'geometry_msgs/Twist')
    client.publish(7, b'{"linear": {"x": "fast"}}')                # not a number
    client.publish(7, b'\x00\x01garbage')
    _spin(ros, director, director.sim_time + 0.5)
    client.wait(lambda: len(client.statuses) >= n + 6, what='status answers')
    text = ' | '.join(s['message'] for s in client.statuses[n:])
    for words in ('only takes cmd_vel', 'expected geometry_msgs/Twist', 'linear.x',
                  'not a JSON'):
        assert words in text
    assert client.closed is None
    assert abs(director.log['truth'][-1][1]) < 0.02          # nothing of it moved the robot


def _drive(client, ros, director, view):
    client.advertise(8, 'cmd_vel', 'geometry_msgs/msg/Twist')
    forwarded = view.view.client_commands
    last = [-math.inf]

    def teleop():                      # what the Teleop panel does: publish at 20 Hz -- of
        if director.sim_time - last[0] >= 0.05:    # sim time: the lockstep loop runs many
            last[0] = director.sim_time            # times faster than real time, and a
            client.publish(8, json.dumps({         # wall-clock rate would leave gaps
                'linear': {'x': 0.3, 'y': 0, 'z': 0},  # longer than cmd_vel_timeout
                'angular': {'x': 0, 'y': 0, 'z': 0.0}}).encode())

    start = director.sim_time
    _spin(ros, director, start + 3.0, check=teleop)
    assert view.view.client_commands > forwarded + 10
    t, v = np.array([(r[0], r[1]) for r in director.log['truth']]).T
    assert v[t > start + 2.5].mean() == pytest.approx(0.3, abs=0.03)
    # the client stops: the controllers' cmd_vel watchdog stops the robot
    stop = director.sim_time
    _spin(ros, director, stop + 3.0)
    t, v, phi = np.array([(r[0], r[1], r[2]) for r in director.log['truth']]).T
    assert np.abs(v[t > stop + 2.5]).max() < 0.05
    assert np.abs(phi[t > start]).max() < 0.2                 # and it kept its balance
    # the signals: the command as sent (the client's last 0.3 m/s) and as obeyed (0 once
    # older than cmd_vel_timeout, 0.5 s)
    ros.spin_until(lambda: client.messages['/signals'][-1][0] * 1e-9 > stop + 2.0,
                   wall_timeout=20)
    rows = [(t_ns * 1e-9, json.loads(p).get('cmd_vel')) for t_ns, p in
            client.messages['/signals']]            # (none before the first command)
    driving = [c for t, c in rows if start + 1.0 < t < stop - 0.1]
    stopped = [c for t, c in rows if t > stop + 1.0]
    assert driving and all(c['speed'] == c['effective_speed'] == 0.3 for c in driving)
    assert stopped and all((c['speed'], c['effective_speed']) == (0.3, 0.0) for c in stopped)


def _services(client, ros, director):
    client.request('balance_controller/arm', b'{"data": true}', 1)
    client.request('balance_controller/arm', b'{"data": "yes"}', 2)
    ros.spin_until(lambda: client.answered(1) and client.answered(2), wall_timeout=20)
    armed = json.loads(client.responses[1])
    assert armed == {'success': True, 'message': 'armed'}
    assert 2 in client.failures and 'true or false' in client.failures[2]
    # the reset (the robot stays up through it: test_faults_graph)
    client.request('plant_sim/reset', b'{}', 3)
    ros.spin_until(lambda: client.answered(3), wall_timeout=20)
    reset = json.loads(client.responses[3])
    assert reset['success'] and 'x=0' in reset['message']
    _spin(ros, director, director.sim_time + 0.05)
    assert abs(director.log['truth'][-1][5]) < 0.01           # back at X = 0 after the drive


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_mip_run_foxglove_hands_cmd_vel_to_the_client(tmp_path, domain_id, monkeypatch):
    """``mip run --foxglove``: the scenario's commands stop at the client's first."""
    from mip_control.cli.main import build_parser
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    port = _free_port()
    (tmp_path / 'hold.yaml').write_text('steps: [{arm: true}, {duration: 4.0}]\n')
    # at 4x real time: the client (connected in wall time, while the run starts up) drives
    # most of the 4 s
    args = build_parser().parse_args(['run', '--foxglove', '--foxglove-port', str(port),
                                      '--out', str(tmp_path / 'runs'),
                                      '--scenario', str(tmp_path / 'hold.yaml'),
                                      '--rtf', '4'])
    stop = threading.Event()
    errors = []

    def drive():
        try:
            client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout=30)
            client.advertise(1, '/cmd_vel', 'geometry_msgs/Twist')
            while not stop.wait(0.03) and client.closed is None:
                try:
                    client.publish(1, b'{"linear": {"x": -0.25}, "angular": {"z": 0.5}}')
                except websockets.ConnectionClosed:      # the run ended
                    break
            client.close()
        except Exception as exc:        # reported by the main thread
            errors.append(exc)

    thread = threading.Thread(target=drive, daemon=True)
    thread.start()
    try:
        assert args.handler(args) == 0
    finally:
        stop.set()
        thread.join(10)
    assert not errors
    from mip_control.analysis.runs import load_run
    (bag,) = (p for p in (tmp_path / 'runs').iterdir() if p.is_dir())
    run = load_run(bag)                      # what the run recorded, as mip analyze reads it
    truth, command = run['truth'], run['command']
    client_rows = command['v'] == -0.25
    assert client_rows.sum() > 10
    first = np.argmax(client_rows)
    assert client_rows[first:].all()                      # the scenario's zeros stopped
    assert command['t'][first] < 2.0                      # driven for more than 2 s
    late = truth['t'] > command['t'][first] + 1.5
    assert truth['yaw_rate'][late].mean() == pytest.approx(0.5, abs=0.05)
    assert truth['v'][late].mean() < -0.1                  # backwards, ramping to -0.25


def test_mip_view_layout_and_a_busy_port(tmp_path, capfd, domain_id, monkeypatch):
    from mip_control.cli.main import main
    out = tmp_path / 'layout.json'
    assert main(['view', '--layout', str(out)]) == 0
    from mip_control.view.layout import layout_json
    assert out.read_text() == layout_json()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        capfd.readouterr()
        assert main(['view', '--foxglove-port', str(busy.getsockname()[1])]) == 2
    err = capfd.readouterr().err.strip()
    assert err.count('\n') == 0 and 'Address already in use' in err


def test_listening_beyond_loopback_warns(capsys):
    import argparse

    from mip_control.cli.live import view_options
    from mip_control.config import load_config
    config = load_config('twsbt.yaml')
    opts = view_options(argparse.Namespace(foxglove_host='0.0.0.0', foxglove_port=0), config)
    assert 'listens on 0.0.0.0' in capsys.readouterr().err
    assert (opts['limit'], opts['unit']) == (15.0, 'N m')
    assert opts['geometry'].body_height == pytest.approx(1.80)
    view_options(argparse.Namespace(foxglove_host='127.0.0.1', foxglove_port=0), config)
    assert capsys.readouterr().err == ''
