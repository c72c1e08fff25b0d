"""Keyboard teleop logic for ``mip teleop`` (no rclpy).

Key layout (that of the common ``teleop_twist_keyboard``)::

    u    i    o          i forward, , backward, j turn left (CCW, +angular.z), l turn right
    j    k    l          u/o forward + left/right, m/. backward, the rear swinging to the
    m    ,    .          left/right of the robot (as teleop_twist_keyboard), k or space: stop

    q/z  both speeds x1.1 / x0.9     w/x  linear only     e/c  angular only
    Ctrl-C quit

Held and released keys
----------------------
A terminal delivers characters, not key-down/key-up events: holding a key produces the
character once, then, after the keyboard's *initial repeat delay* (about 0.5 s on X11,
Wayland, GNOME, KDE and macOS; 0.25 s on the Linux console), repeats at the *repeat rate*
(typically 25-33 per second, i.e. every 30-40 ms). A motion key is therefore treated as
*held* while its characters keep arriving and as *released* when none has arrived for
``release_timeout`` seconds. The default 0.6 s is longer than the usual initial repeat
delay, so the gap between the first character and the first repeat does not look like a
release (the robot would otherwise stutter once at the start of every key press); it is
short enough that the robot stops within about 0.6 s of letting go of the key. With a
longer repeat delay configured in the desktop, raise ``--release-timeout`` accordingly.

The teleop keeps publishing at its rate after the release too (zero commands), so the
controllers' own ``cmd_vel_timeout`` (0.5 s) never fires in between and the robot does not
stutter; a plain ``teleop_twist_keyboard``, which publishes only on key events, relies on
that timeout instead (see :class:`mip_control.control.laws.CommandFilter`).

There is no acceleration ramp here: the controllers shape the reference themselves
(``max_accel`` / ``max_yaw_accel``), whatever the source of ``cmd_vel``.
"""
from __future__ import annotations

import termios
from dataclasses import dataclass

__all__ = ['MOVE_BINDINGS', 'SPEED_BINDINGS', 'STOP_KEYS', 'QUIT_KEYS', 'DEFAULT_SPEED',
           'DEFAULT_TURN', 'DEFAULT_RATE', 'DEFAULT_RELEASE_TIMEOUT', 'SPEED_STEP',
           'KeyTeleop', 'raw_attributes', 'help_text', 'status_line']

DEFAULT_SPEED = 0.5             # m/s, linear.x for a full forward key
DEFAULT_TURN = 1.0              # rad/s, angular.z for a full turn key
DEFAULT_RATE = 20.0             # Hz, cmd_vel publication rate
DEFAULT_RELEASE_TIMEOUT = 0.6   # s, > initial key-repeat delay (~0.5 s); see module doc
SPEED_STEP = 0.1                # 10 % per speed key

#: key -> (linear direction, angular direction); angular +1 = counter-clockwise (REP-103)
MOVE_BINDINGS: dict[str, tuple[int, int]] = {
    'i': (1, 0), ',': (-1, 0), 'j': (0, 1), 'l': (0, -1),
    'u': (1, 1), 'o': (1, -1), 'm': (-1, -1), '.': (-1, 1),
}
#: key -> (factor on the linear speed, factor on the angular speed)
SPEED_BINDINGS: dict[str, tuple[float, float]] = {
    'q': (1 + SPEED_STEP, 1 + SPEED_STEP), 'z': (1 - SPEED_STEP, 1 - SPEED_STEP),
    'w': (1 + SPEED_STEP, 1.0), 'x': (1 - SPEED_STEP, 1.0),
    'e': (1.0, 1 + SPEED_STEP), 'c': (1.0, 1 - SPEED_STEP),
}
STOP_KEYS = frozenset('k ')
QUIT_KEYS = frozenset('\x03')   # Ctrl-C (raw mode: it arrives as a character, not SIGINT)


@dataclass
class KeyTeleop:
    """Key presses to ``(linear.x, angular.z)`` with held/released detection.

    Time is passed in explicitly (seconds, any monotonic clock), so the logic is tested
    with an injected clock.

    Parameters
    ----------
    speed : float
        Linear speed of a full forward/backward key (m/s).
    turn : float
        Angular speed of a full turn key (rad/s).
    release_timeout : float
        A motion key counts as held while its characters (key repeats) arrive with gaps
        of at most this (s); after a longer gap it is released and the command is zero.
    """

    speed: float = DEFAULT_SPEED
    turn: float = DEFAULT_TURN
    release_timeout: float = DEFAULT_RELEASE_TIMEOUT
    key: str | None = None           # the motion key last pressed
    key_time: float | None = None    # when its last character arrived

    def press(self, key: str, now: float) -> str:
        """Handle one character; returns ``'move'``, ``'stop'``, ``'speed'``, ``'quit'``
        or ``'ignored'``.

        A speed key rescales the command at once but does not extend the hold of the
        motion key (the terminal now repeats the speed key, not the motion key).
        """
        if key in QUIT_KEYS:
            self.key = self.key_time = None
            return 'quit'
        if key in MOVE_BINDINGS:
            self.key, self.key_time = key, now
            return 'move'
        if key in STOP_KEYS:
            self.key = self.key_time = None
            return 'stop'
        if key in SPEED_BINDINGS:
            fv, fw = SPEED_BINDINGS[key]
            self.speed *= fv
            self.turn *= fw
            return 'speed'
        return 'ignored'

    def held(self, now: float) -> bool:
        """True while the last motion key's repeats keep arriving."""
        return (self.key is not None and self.key_time is not None
                and now - self.key_time <= self.release_timeout)

    def command(self, now: float) -> tuple[float, float]:
        """``(linear.x m/s, angular.z rad/s)`` to publish at ``now``."""
        if not self.held(now):
            return 0.0, 0.0
        dv, dw = MOVE_BINDINGS[self.key]
        return dv * self.speed, dw * self.turn


def raw_attributes(attrs: list) -> list:
    """Terminal attributes for key-by-key input, from a ``termios.tcgetattr`` list.

    Like ``tty.setraw`` on the input side (no echo, no line buffering, no signal keys:
    Ctrl-C arrives as ``'\\x03'``, no flow control, no CR translation; reads return after
    one byte), but output processing (``OPOST``) is kept so ``'\\n'`` still starts a new
    line for log messages written while the teleop runs.
    """
    new = [list(a) if isinstance(a, list) else a for a in attrs]
    iflag, _oflag, cflag, lflag = 0, 1, 2, 3
    new[iflag] &= ~(termios.BRKINT | termios.ICRNL | termios.INPCK | termios.ISTRIP
                    | termios.IXON)
    new[cflag] = (new[cflag] & ~(termios.CSIZE | termios.PARENB)) | termios.CS8
    new[lflag] &= ~(termios.ECHO | termios.ICANON | termios.IEXTEN | termios.ISIG)
    cc = new[6]
    cc[termios.VMIN] = 1 if isinstance(cc[termios.VMIN], int) else b'\x01'
    cc[termios.VTIME] = 0 if isinstance(cc[termios.VTIME], int) else b'\x00'
    return new


def help_text(speed: float, turn: float, rate: float, release_timeout: float,
              topic: str = 'cmd_vel', stamped: bool = False) -> str:
    """The banner printed once at start-up (lines separated by ``'\\r\\n'``)."""
    lines = [
        f"mip teleop: {'TwistStamped' if stamped else 'Twist'} on {topic} at {rate:g} Hz "
        f'while a key is held (released after {release_timeout:g} s without key repeats)',
        '',
        '   u    i    o      i/, forward/backward   j/l turn left (CCW)/right',
        '   j    k    l      u/o forward + left/right   m/. backward + turn',
        '   m    ,    .      k or space: stop',
        '',
        '   q/z both speeds +/-10 %   w/x linear only   e/c angular only',
        '   Ctrl-C quit',
        '',
        f'   speed {speed:.3f} m/s   turn {turn:.3f} rad/s',
        '',
    ]
    return '\r\n'.join(lines) + '\r\n'


def status_line(v: float, w: float, speed: float, turn: float, key: str | None) -> str:
    """The one updating status line (no line end; under 80 columns so it never wraps)."""
    held = f"key '{key}'" if key else 'no key '
    return (f'linear.x {v:+.3f} m/s  angular.z {w:+.3f} rad/s  {held} '
            f'speed {speed:.3f} turn {turn:.3f}')
