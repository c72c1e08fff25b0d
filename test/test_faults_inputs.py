"""Fault injection on the inputs: a cmd_vel flood, rogue /clock messages (marker
``faults``).

The four nodes as separate processes at real-time pacing, as in test_faults_graph.py (its
``Graph`` and operator); pitch from ``ground_truth/odom``. Each test prints what it
measured.
"""
from __future__ import annotations

import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from test_faults_graph import _up_and_armed, graph  # noqa: F401 (graph: the fixture)

from mip_control.ros.qos import CLOCK_QOS

pytestmark = [pytest.mark.faults, pytest.mark.slow]

_FLOOD = Path(__file__).with_name('flood_publisher.py')


def _drive_window(g, speed: float, seconds: float) -> dict:
    """Drive for ``seconds`` (20 Hz cmd_vel); max |pitch|, wheel_cmd in the window's 0.5
    to 4.5 s, and the balance controller's states other than armed."""
    n0, s0 = len(g.op.truth), len(g.op.states)
    t0 = time.monotonic()
    g.drive(speed, seconds)
    wheel = sum(1 for w in g.op.wheel_times if t0 + 0.5 <= w < t0 + 4.5)
    return {'pitch': max(abs(p) for _, p in g.op.truth[n0:]), 'wheel_cmd': wheel,
            'states': [s for s in g.op.states[s0:] if s[1] != 'armed']}


def _flood_window(g, topic: str) -> dict:
    """Two flood publishers on ``topic`` for 5 s while driving 0.3 m/s; the drive window
    (:func:`_drive_window`, 7 s from when both publish) and their rates (Hz)."""
    floods = [subprocess.Popen([sys.executable, str(_FLOOD), '5.0', '0.3', topic],
                               env=dict(g.env), stdout=subprocess.PIPE, text=True)
              for _ in range(2)]
    try:
        waiting = list(floods)
        while waiting:                              # driving on while they start
            g.drive(0.3, 0.05)
            ready, _, _ = select.select([p.stdout for p in waiting], [], [], 0)
            for p in [p for p in waiting if p.stdout in ready]:
                assert p.stdout.readline().strip() == 'matched'
                waiting.remove(p)
        window = _drive_window(g, 0.3, 7.0)
        rates = []
        for p in floods:
            n, seconds = p.communicate(timeout=30)[0].split()
            rates.append(int(n) / float(seconds))
    finally:
        for p in floods:
            if p.poll() is None:
                p.kill()
                p.wait()
    return {**window, 'rates': rates}


def test_a_cmd_vel_flood_leaves_the_control_period_alone(graph):  # noqa: F811
    """Two publishers flood cmd_vel with the same 0.3 m/s (as fast as rclpy publishes, for
    5 s) while the robot drives at 0.3 m/s: the same max |pitch| as in the 6 s before the
    flood (within 0.02 rad; the 2 s after the flood count too), no safety event, the flood
    counted on diagnostics; and as many wheel_cmd as under the same two publishers on a
    topic nobody subscribes (they are two busy processes on the machine's two cores: what
    is measured is what the nodes do with the messages)."""
    g = graph()
    _up_and_armed(g)
    g.drive(0.3, 3.0)                               # past the start from rest
    calm = _drive_window(g, 0.3, 6.0)
    unheard = _flood_window(g, 'cmd_vel_unheard')
    flooded = _flood_window(g, 'cmd_vel')
    g.spin_for(1.2)                                 # the diagnostics after the flood
    diag = g.op.balance
    out = g.output('balance_controller')
    print(f"\ncmd_vel flood at {flooded['rates'][0]:.0f} + {flooded['rates'][1]:.0f} Hz: max "
          f"|pitch| {flooded['pitch']:.4f} rad (unflooded {calm['pitch']:.4f}), wheel_cmd "
          f"{flooded['wheel_cmd']} in 4 s (unflooded {calm['wheel_cmd']}; "
          f"{unheard['wheel_cmd']} under the same publishers on a topic nobody hears, "
          f"{unheard['rates'][0]:.0f} + {unheard['rates'][1]:.0f} Hz), full cmd_vel queues "
          f"{diag.get('cmd_vel_full_queue')}, taken {diag.get('cmd_vel_taken')}")
    # a flood: each publisher alone fills the queue (10) within a control period (5 ms)
    assert min(flooded['rates']) > 2000
    assert abs(flooded['pitch'] - calm['pitch']) <= 0.02
    assert flooded['wheel_cmd'] >= 0.9 * unheard['wheel_cmd']
    assert not flooded['states'] and not calm['states'] and not unheard['states']
    assert 'disarmed' not in out and 'jumped back' not in out, out[-2000:]
    assert int(diag['cmd_vel_full_queue']) > 100    # the flood was seen and counted
    assert int(diag['cmd_vel_taken']) > int(diag['cmd_vel_used'])


def test_rogue_clock_messages_are_dropped_and_nothing_goes_stale(graph):  # noqa: F811
    """While the robot drives, a rogue publisher sends /clock an hour ahead (5 times) and
    ten seconds back (5 times): every node on sim time drops them (counted), the
    estimate never goes stale, the robot stays armed and upright."""
    g = graph()
    _up_and_armed(g)
    rogue = g.op.create_publisher(Clock, 'clock', CLOCK_QOS)
    status = {}
    g.op.create_subscription(DiagnosticArray, 'diagnostics', lambda m: status.update(
        {s.name.split('/')[-1]: {kv.key: kv.value for kv in s.values} for s in m.status}), 10)
    g.drive(0.3, 2.0)                               # driving, past the start transient
    while g.op.truth[-1][0] < 12.0:                 # (ten seconds back is a valid time)
        g.drive(0.3, 0.2)
    n0, s0 = len(g.op.truth), len(g.op.states)
    for offset in [3600.0] * 5 + [-10.0] * 5:
        msg = Clock()
        t = g.op.truth[-1][0] + offset
        msg.clock.sec, msg.clock.nanosec = int(t), int(round((t % 1) * 1e9))
        rogue.publish(msg)
        g.drive(0.3, 0.3)
    g.drive(0.3, 1.5)
    worst = max(abs(p) for _, p in g.op.truth[n0:])
    states = [s for s in g.op.states[s0:] if s[1] != 'armed']
    nodes = ('balance_controller', 'steering_controller', 'state_estimator')   # (stop order)
    dropped = {n: (int(status[n].get('dropped_clock_future', 0)),
                   int(status[n].get('dropped_clock_past', 0))) for n in nodes}
    logs = {n: g.output(n) for n in nodes}
    print(f'\n5 rogue /clock an hour ahead, 5 ten seconds back: dropped (ahead, back) '
          f'{dropped}, max |pitch| {worst:.4f} rad, states {states}')
    assert 'stale' not in logs['state_estimator'], logs['state_estimator'][-2000:]
    assert 'disarmed' not in logs['balance_controller'], logs['balance_controller'][-2000:]
    assert not states and worst < 0.05
    assert sum(a for a, _ in dropped.values()) >= 5 and sum(b for _, b in dropped.values()) >= 5
    assert all(a + b >= 1 for a, b in dropped.values()), dropped
    assert all(int(status[n]['clock_restarts']) == 0 for n in nodes)
