"""Pure tests of the keyboard teleop logic (mip_control.ros.teleop_keys) and of how the
controllers' cmd_vel shaping (control.laws.CommandFilter) behaves with a stock
teleop_twist_keyboard, which publishes one plain Twist per key event."""
from __future__ import annotations

import argparse
import math
import termios

import pytest

from mip_control.cli.teleop import add_teleop_arguments, teleop_main
from mip_control.control.laws import CommandFilter
from mip_control.ros.teleop_keys import (
    DEFAULT_RELEASE_TIMEOUT,
    DEFAULT_SPEED,
    DEFAULT_TURN,
    KeyTeleop,
    help_text,
    raw_attributes,
    status_line,
)

# ----------------------------------------------------------------------------- key map

@pytest.mark.parametrize('key, expected', [
    ('i', (0.5, 0.0)), (',', (-0.5, 0.0)), ('j', (0.0, 1.0)), ('l', (0.0, -1.0)),
    ('u', (0.5, 1.0)), ('o', (0.5, -1.0)), ('m', (-0.5, -1.0)), ('.', (-0.5, 1.0)),
])
def test_key_map_teleop_twist_keyboard_layout(key, expected):
    t = KeyTeleop()
    assert t.press(key, 10.0) == 'move'
    assert t.command(10.0) == expected


def test_defaults():
    assert (DEFAULT_SPEED, DEFAULT_TURN, DEFAULT_RELEASE_TIMEOUT) == (0.5, 1.0, 0.6)


def test_stop_quit_and_ignored_keys():
    t = KeyTeleop()
    t.press('i', 0.0)
    assert t.press('a', 0.01) == 'ignored'          # unbound: no effect
    assert t.command(0.01) == (0.5, 0.0)
    assert t.press('k', 0.02) == 'stop'             # immediate, no release wait
    assert t.command(0.02) == (0.0, 0.0)
    t.press('j', 0.03)
    assert t.press(' ', 0.04) == 'stop' and t.command(0.04) == (0.0, 0.0)
    t.press('i', 0.05)
    assert t.press('\x03', 0.06) == 'quit' and t.command(0.06) == (0.0, 0.0)


# ----------------------------------------------------------------------------- scaling

def test_speed_keys_scale_by_ten_percent():
    t = KeyTeleop()
    t.press('q', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.55, 1.1))
    t.press('z', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.495, 0.99))
    t = KeyTeleop()
    t.press('w', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.55, 1.0))
    t.press('x', 0.0)
    t.press('x', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.5 * 1.1 * 0.9 * 0.9, 1.0))
    t = KeyTeleop()
    t.press('e', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.5, 1.1))
    t.press('c', 0.0)
    assert (t.speed, t.turn) == pytest.approx((0.5, 0.99))


def test_scaling_applies_to_the_held_key_but_does_not_extend_the_hold():
    t = KeyTeleop()
    t.press('u', 0.0)
    assert t.press('q', 0.3) == 'speed'
    assert t.command(0.3) == pytest.approx((0.55, 1.1))
    # the q repeats do not keep 'u' held: released 0.6 s after the last 'u'
    for k in range(1, 30):
        t.press('q', 0.3 + 0.033 * k)
    assert t.command(0.6) != (0.0, 0.0)
    assert t.command(0.61) == (0.0, 0.0)


# ----------------------------------------------------------------------- held / release

def _repeats(t0: float, t1: float, delay: float = 0.5, interval: float = 0.033):
    """Key characters of a key held from t0 to t1: the press, the initial delay, repeats."""
    times = [t0]
    t = t0 + delay
    while t <= t1:
        times.append(t)
        t += interval
    return times


def test_repeats_every_33_ms_keep_the_key_held_then_release_after_the_timeout():
    t = KeyTeleop(release_timeout=0.6)
    chars = _repeats(1.0, 3.0)
    # sample at 1 kHz between the characters: held the whole time, no stutter in the
    # 0.5 s initial-repeat gap (0.5 < 0.6)
    now, k = 1.0, 0
    samples = []
    while now < 3.0:
        while k < len(chars) and chars[k] <= now:
            t.press('i', chars[k])
            k += 1
        samples.append(t.command(now))
        now += 0.001
    assert set(samples) == {(0.5, 0.0)}
    last = chars[-1]
    assert t.held(last + 0.599) and t.command(last + 0.599) == (0.5, 0.0)
    assert not t.held(last + 0.601) and t.command(last + 0.601) == (0.0, 0.0)


def test_a_gap_longer_than_the_release_timeout_releases_and_a_new_press_holds_again():
    t = KeyTeleop(release_timeout=0.6)
    for c in _repeats(0.0, 1.0):
        t.press('l', c)
    last = max(_repeats(0.0, 1.0))
    assert t.command(last + 0.5) == (0.0, -1.0)
    assert t.command(last + 0.65) == (0.0, 0.0)       # gap 0.65 > 0.6: released
    t.press('l', last + 0.7)
    assert t.command(last + 0.7) == (0.0, -1.0)


def test_a_short_release_timeout_would_stutter_in_the_initial_repeat_delay():
    """Why the default is 0.6 s: with 0.4 s the 0.5 s initial delay looks like a release."""
    t = KeyTeleop(release_timeout=0.4)
    t.press('i', 0.0)
    assert t.command(0.45) == (0.0, 0.0)
    t.press('i', 0.5)
    assert t.command(0.5) == (0.5, 0.0)


# ------------------------------------------------------------------ terminal and text

def test_raw_attributes_clear_input_processing_and_keep_output_processing():
    cooked = [termios.ICRNL | termios.IXON | termios.BRKINT,
              termios.OPOST | termios.ONLCR,
              termios.CS7 | termios.PARENB | termios.CREAD,
              termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN | termios.ECHOE,
              termios.B38400, termios.B38400, [b'\x00'] * 32]
    raw = raw_attributes(cooked)
    assert raw[0] & (termios.ICRNL | termios.IXON | termios.BRKINT) == 0
    assert raw[1] == termios.OPOST | termios.ONLCR
    assert raw[2] & termios.CSIZE == termios.CS8 and not raw[2] & termios.PARENB
    assert raw[3] & (termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN) == 0
    assert raw[3] & termios.ECHOE                      # untouched bits stay
    assert raw[6][termios.VMIN] == b'\x01' and raw[6][termios.VTIME] == b'\x00'
    assert cooked[3] & termios.ECHO and cooked[6][termios.VMIN] == b'\x00'   # a copy


def test_banner_and_status_line():
    text = help_text(0.55, 1.1, 20.0, 0.6)
    assert 'speed 0.550 m/s' in text and 'turn 1.100 rad/s' in text and 'Ctrl-C' in text
    assert '\n' not in text.replace('\r\n', '')        # CR LF only (raw terminal)
    line = status_line(0.5, -1.0, 0.5, 1.0, 'o')
    assert 'linear.x +0.500' in line and 'angular.z -1.000' in line and "'o'" in line
    assert '\n' not in line and '\r' not in line and len(line) < 80
    assert len(status_line(-10.0, -10.0, 10.0, 10.0, None)) < 80


# ------------------------------------------------------------------------ CLI handler

def _args(*argv):
    p = argparse.ArgumentParser()
    add_teleop_arguments(p)
    return p.parse_args(list(argv))


def test_arguments_defaults_and_ros_args_remainder():
    a = _args()
    assert (a.rate, a.release_timeout, a.speed, a.turn, a.stamped, a.script,
            a.use_sim_time, a.ros_args) == (20.0, 0.6, 0.5, 1.0, False, None, False, [])
    a = _args('--stamped', '--rate', '10', '--ros-args', '-r', '__ns:=/robot2')
    assert a.stamped and a.rate == 10.0 and a.ros_args == ['-r', '__ns:=/robot2']


@pytest.mark.parametrize('argv, message', [
    (['--rate', '0'], '--rate must be a positive number'),
    (['--release-timeout', 'nan'], '--release-timeout must be a positive number'),
    (['--script', '/nonexistent/scenario.yaml'], 'cannot read scenario'),
    ([], 'needs a terminal on stdin'),
])
def test_teleop_main_refuses_bad_input_with_status_2(argv, message, capsys, monkeypatch):
    with open('/dev/null') as devnull:
        monkeypatch.setattr('sys.stdin', devnull)
        assert teleop_main(_args(*argv)) == 2
    err = capsys.readouterr().err
    assert err.startswith('mip teleop: error: ') and message in err
    assert err.count('\n') == 1


# ------------------------------------------- the controllers with a stock keyboard teleop

DT = 0.005   # 200 Hz control period


def _run_filter(f: CommandFilter, events: dict[int, float], t_end: float):
    """Step ``f`` at 200 Hz; ``events`` maps a step index to a cmd_vel value received
    just before that step (a stock teleop: one message per key event)."""
    out = []
    for k in range(int(round(t_end / DT)) + 1):
        now = k * DT
        if k in events:
            f.set_target(events[k], now)
        out.append((now, f.step(now, DT), f.timed_out))
    return out


def _at(trace, t):
    return min(trace, key=lambda row: abs(row[0] - t))


def test_stock_teleop_single_twist_holds_with_cmd_vel_timeout_0():
    """balance_controller defaults (max_speed 1, max_accel 1) with cmd_vel_timeout: 0."""
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.0), {0: 0.5}, 10.0)
    assert _at(trace, 0.25)[1] == pytest.approx(0.25, abs=2 * DT)     # ramp at 1 m/s^2
    assert all(v == pytest.approx(0.5) for t, v, _ in trace if t >= 0.51)
    assert not any(timed_out for _, _, timed_out in trace)


def test_stock_teleop_single_twist_ramps_to_zero_with_default_timeout():
    """Default cmd_vel_timeout 0.5 s: one key press is a 0.5 s nudge, then a ramp to 0."""
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.5), {0: 0.5}, 3.0)
    peak = max(v for _, v, _ in trace)
    assert peak == pytest.approx(0.5, abs=DT)
    assert _at(trace, 0.75)[1] == pytest.approx(0.25, abs=2 * DT)  # ramping down at 1 m/s^2
    assert all(v == 0.0 for t, v, _ in trace if t >= 1.02)
    assert _at(trace, 2.0)[2]                                    # reported as timed out


def test_steering_filter_single_twist_with_and_without_timeout():
    """steering_controller defaults: max_yaw_rate 1.5 rad/s, max_yaw_accel 3 rad/s^2."""
    held = _run_filter(CommandFilter(1.5, 3.0, 0.0), {0: 1.0}, 5.0)
    assert _at(held, 5.0)[1] == pytest.approx(1.0)
    timed = _run_filter(CommandFilter(1.5, 3.0, 0.5), {0: 1.0}, 2.0)
    assert _at(timed, 0.45)[1] == pytest.approx(1.0)
    assert all(v == 0.0 for t, v, _ in timed if t >= 0.5 + 1.0 / 3.0 + 2 * DT)


def test_stock_teleop_held_key_keeps_driving_with_default_timeout():
    """A held key: one Twist at the press, repeats after 0.45 s, then every 33 ms
    (a key-repeat delay below the 0.5 s timeout), released at 3 s."""
    times = [0.0] + [0.45 + k * 0.033 for k in range(int((3.0 - 0.45) / 0.033) + 1)]
    events = {int(round(t / DT)): 0.5 for t in times}
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.5), events, 5.0)
    assert all(v == pytest.approx(0.5) for t, v, _ in trace if 0.5 <= t <= times[-1] + 0.5)
    assert not any(to for t, _, to in trace if t <= times[-1] + 0.5)
    assert all(v == 0.0 for t, v, _ in trace if t >= times[-1] + 0.5 + 0.5 + 2 * DT)


def test_stock_teleop_repeat_delay_above_the_timeout_dips_the_reference():
    """With a 0.6 s initial key-repeat delay the default 0.5 s timeout fires once between
    the press and the first repeat: the reference dips by ~0.1 m/s (max_accel x 0.1 s)
    before the repeats resume -- a mild stutter, avoided by a larger cmd_vel_timeout or
    by ``mip teleop``, which publishes at a steady rate."""
    times = [0.0] + [0.6 + k * 0.033 for k in range(40)]
    events = {int(round(t / DT)): 0.5 for t in times}
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.5), events, 2.0)
    dip = min(v for t, v, _ in trace if 0.5 <= t <= 0.6)
    assert dip == pytest.approx(0.5 - 0.1, abs=2 * DT)
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.7), events, 2.0)
    assert min(v for t, v, _ in trace if 0.5 <= t <= 1.5) == pytest.approx(0.5)


def test_mip_teleop_at_20_hz_never_times_out_the_controller():
    """mip teleop publishes at 20 Hz also after the release (zeros)."""
    events = {int(round(k * 0.05 / DT)): (0.5 if k * 0.05 < 2.0 else 0.0) for k in range(80)}
    trace = _run_filter(CommandFilter(1.0, 1.0, 0.5), events, 4.0)
    assert not any(to for _, _, to in trace)
    assert _at(trace, 1.9)[1] == pytest.approx(0.5)
    assert all(v == 0.0 for t, v, _ in trace if t >= 2.0 + 0.5 + 2 * DT)
    assert math.isclose(_at(trace, 2.25)[1], 0.25, abs_tol=0.06)
