"""Scripted drives for ``mip run`` and ``mip teleop --script`` (no rclpy).

A scenario is a list of steps, each held for ``duration`` seconds of sim time::

    steps:
      - {arm: true}                    # request arming (no duration: instantaneous)
      - {duration: 2.0}                # hold still
      - {duration: 3.0, linear: 0.5}   # m/s forward
      - {duration: 2.0, angular: 1.0}  # rad/s counter-clockwise
      - {duration: 2.0}
      - {push: [20.0, 0.0, 0.0]}       # disturbance force x (N), torque y, z (N m)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

__all__ = ['Step', 'Scenario', 'DEFAULT_SCENARIO', 'load_scenario']

_KEYS = {'duration', 'linear', 'angular', 'arm', 'push'}


@dataclass(frozen=True)
class Step:
    """One scenario step: a command held for ``duration`` s, or an instant event."""

    start: float
    duration: float = 0.0
    linear: float = 0.0
    angular: float = 0.0
    arm: bool | None = None
    push: tuple[float, float, float] | None = None


class Scenario:
    """Time-indexed scripted commands."""

    def __init__(self, steps: list[dict], source: str = 'scenario'):
        self.source = source
        self.steps: list[Step] = []
        t = 0.0
        for i, raw in enumerate(steps):
            if not isinstance(raw, dict) or not set(raw) <= _KEYS or not raw:
                raise ValueError(f'{source}: step {i} must be a mapping with keys from '
                                 f'{sorted(_KEYS)}, got {raw!r}')
            try:
                duration = float(raw.get('duration', 0.0))
                push = raw.get('push')
                push = None if push is None else tuple(float(v) for v in push)
                step = Step(t, duration, float(raw.get('linear', 0.0)),
                            float(raw.get('angular', 0.0)),
                            None if 'arm' not in raw else bool(raw['arm']), push)
            except (TypeError, ValueError) as exc:
                raise ValueError(f'{source}: step {i}: {exc}') from None
            if not (math.isfinite(duration) and duration >= 0):
                raise ValueError(f'{source}: step {i}: duration {duration!r} s is not a finite '
                                 'number >= 0')
            if push is not None and len(push) != 3:
                raise ValueError(f'{source}: step {i}: push needs 3 values, got {len(push)}')
            if push is not None and not all(math.isfinite(v) for v in push):
                raise ValueError(f'{source}: step {i}: push values must be finite, got '
                                 f'{list(push)}')
            self.steps.append(step)
            t += duration
        self.duration = t

    def command(self, t: float) -> tuple[float, float]:
        """``(linear.x, angular.z)`` commanded at sim time ``t``."""
        for s in self.steps:
            if s.duration > 0 and s.start <= t < s.start + s.duration:
                return s.linear, s.angular
        return 0.0, 0.0

    def events(self) -> list[Step]:
        """Instant steps (arm, push) in time order."""
        return [s for s in self.steps if s.arm is not None or s.push is not None]


DEFAULT_SCENARIO = [
    {'arm': True}, {'duration': 2.0}, {'duration': 3.0, 'linear': 0.5},
    {'duration': 2.0, 'angular': 1.0}, {'duration': 2.0},
]


def load_scenario(path: str | Path | None) -> Scenario:
    """Read a scenario YAML (``steps: [...]``); ``None`` gives the default drive."""
    if path is None:
        return Scenario(DEFAULT_SCENARIO, 'default scenario')
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'{path}: cannot read scenario: {exc}') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('steps'), list):
        raise ValueError(f"{path}: a scenario file needs a list 'steps'")
    return Scenario(doc['steps'], str(path))
