"""``mip doctor``'s probe: what a live driver publishes, collected with the node clock (rclpy).

:class:`DoctorNode` (node ``mip_doctor``) subscribes ``imu`` and ``joint_states`` and, for
the active checks, publishes ``wheel_cmd`` (one command per ``joint_states`` sample, so a
driver's command timeout never fires). :func:`run_doctor` runs the phases on it -- the
graph, a window at rest held upright, then either the tilt by hand (passive) or one pulse
per wheel (``active``: from the start every ``joint_states`` sample is answered, 0 V outside
the pulses, stamped like the sample as the package's controllers stamp theirs) -- and hands
the samples to the pure checks
(:mod:`mip_control.analysis.doctor_checks`, :mod:`mip_control.analysis.doctor_wheels`).
The node clock follows ``clock`` when someone publishes it (a simulator), else the wall
clock: the stamps are judged on that time base.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from mip_control.analysis.doctor_checks import (
    Check,
    Graph,
    Stream,
    rest_checks,
    stream_checks,
    tilt_checks,
    topic_checks,
)
from mip_control.analysis.doctor_wheels import Pulse, step_response, wheel_checks
from mip_control.config import Config
from mip_control.conventions import WHEEL_JOINTS, stamp_ns
from mip_control.conventions.interface import LOOP_NODES
from mip_control.ros.graph import namespace_args
from mip_control.ros.messages import wheel_message
from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS

__all__ = ['DoctorSettings', 'doctor_settings', 'DoctorNode', 'run_doctor', 'TILT_TIME',
           'PULSE_TIME', 'TILT_PROMPT', 'ACTIVE_PROMPT']

#: Sim or wall seconds of the tilt by hand.
TILT_TIME = 2.5
TILT_PROMPT = ('now tilt the robot forward by 20 to 45 degrees within a second and hold it '
               f'there, still, until the end ({TILT_TIME:g} s)')
ACTIVE_PROMPT = ('--active: the wheels must be off the ground (robot on a stand or held in '
                 'the air): each wheel gets a pulse of {volts:.3g} {unit} for {time:g} s')
_PRE, PULSE_TIME, _SETTLE = 0.2, 0.5, 0.8      # s before, of and after each pulse
_TARGET_SPEED = 3.0                         # rad/s the model reaches at the pulse's end


@dataclass(frozen=True)
class DoctorSettings:
    """What the checks compare against, from the params file (:func:`doctor_settings`)."""

    duration: float
    active: bool
    sensor_rate: float
    gravity: float
    stamp_tolerance: float
    model_ab: tuple
    delay_margin_ms: float | None
    threshold: float
    volts: float
    unit: str
    namespace: str = ''
    #: wall seconds to wait for the publishers of ``imu`` and ``joint_states`` and their
    #: first samples before the window at rest starts (a driver not found by then fails
    #: the topic checks)
    discovery: float = 3.0


def doctor_settings(config: Config, duration: float = 2.0, active: bool = False,
                    namespace: str = '') -> DoctorSettings:
    """The settings of ``config`` (the robot's params file with its ``--set`` values): the
    sensor rate and encoder counts of plant_sim's section, the model's gravity and held
    wheel, the design's delay margin (``active`` only: the dead time is judged against
    it), the pulse amplitude (the model's wheel at
    :data:`_TARGET_SPEED` after the pulse, at most a quarter of the input limit)."""
    from mip_control.analysis.runs import design_delay_margins
    plant = config.node_params('plant_sim')
    model = config.model('balance_controller')
    a, b = model.held_wheel_dynamics()
    end = PULSE_TIME
    per_volt = float(step_response(end + 1e-3, a, b, 1.0) - step_response(end, a, b, 1.0)) / 1e-3
    volts = min(0.25 * model.input_limit, _TARGET_SPEED / max(per_volt, 1e-12))
    ticks = plant['sensors.encoder_ticks_per_rev']
    margins = design_delay_margins(config) if active else None    # (seconds of design)
    return DoctorSettings(
        duration=float(duration), active=bool(active), sensor_rate=plant['sensor_rate'],
        gravity=model.gravity,
        stamp_tolerance=config.node_params('state_estimator')['stamp_tolerance'],
        model_ab=(a, b), delay_margin_ms=None if margins is None else margins['loop'],
        threshold=3 * 2 * math.pi / ticks if ticks > 0 else 1e-3, volts=volts,
        unit=model.input_unit, namespace=namespace)


class DoctorNode(Node):
    """The probe's node (module docstring): collects, and commands the pulses."""

    def __init__(self, namespace: str = '', **kwargs):
        super().__init__('mip_doctor', cli_args=['--ros-args', *namespace_args(namespace)],
                         **kwargs)
        self.seq = 0
        self.imu_rows: list = []
        self.joint_rows: list = []
        self.imu_frames: set = set()
        self.joint_names: tuple = ()
        self.command: tuple | None = None
        self.command_start: int | None = None
        self.create_subscription(Imu, 'imu', self._on_imu, SENSOR_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR_QOS)
        self.pub_cmd = self.create_publisher(JointState, 'wheel_cmd', COMMAND_QOS)

    def now(self) -> int:
        """Node clock (ns)."""
        return self.get_clock().now().nanoseconds

    def _on_imu(self, msg: Imu) -> None:
        self.seq += 1
        w, f = msg.angular_velocity, msg.linear_acceleration
        self.imu_rows.append((stamp_ns(msg.header.stamp), self.seq, self.now(),
                              w.x, w.y, w.z, f.x, f.y, f.z))
        self.imu_frames.add(msg.header.frame_id)

    def _on_joints(self, msg: JointState) -> None:
        self.seq += 1
        now = self.now()
        names = tuple(msg.name)
        self.joint_names = names
        pos = list(msg.position)
        if all(j in names for j in WHEEL_JOINTS) and len(pos) == len(names):
            row = [pos[names.index(j)] for j in WHEEL_JOINTS]
        else:
            row = [math.nan, math.nan]
        self.joint_rows.append((stamp_ns(msg.header.stamp), self.seq, now, *row))
        if self.command is not None:
            if self.command_start is None:
                self.command_start = now
            # answering the sample, stamped like it (a lockstep simulator steps on it)
            self.pub_cmd.publish(wheel_message(msg.header.stamp, *self.command))

    def streams(self) -> tuple[Stream, Stream]:
        """``(imu, joint_states)`` as collected so far."""
        return (Stream.of(self.imu_rows, self.imu_frames),
                Stream.of(self.joint_rows, names=self.joint_names))

    def graph(self) -> Graph:
        """The types on ``imu``, ``joint_states`` and ``wheel_cmd``'s other subscribers."""
        def types(topic, info):
            return sorted({i.topic_type for i in info(self.resolve_topic_name(topic))
                           if i.node_name != self.get_name()})
        ours = sorted(set(LOOP_NODES[1:]) & {n for n, _ in
                                            self.get_node_names_and_namespaces()})
        return Graph(types('imu', self.get_publishers_info_by_topic),
                     types('joint_states', self.get_publishers_info_by_topic),
                     types('wheel_cmd', self.get_subscriptions_info_by_topic), ours)


def _spin_for(ros, node: DoctorNode, seconds: float, wall_limit: float) -> None:
    """Spin until ``seconds`` of node clock passed (or ``wall_limit`` wall seconds)."""
    end = node.now() + int(seconds * 1e9)
    wall_end = time.monotonic() + wall_limit
    while node.now() < end and time.monotonic() < wall_end:
        ros.spin_once(0.01)


def _discover(ros, node: DoctorNode, active: bool, wall_limit: float = 3.0
              ) -> tuple[bool, bool]:
    """Wait for publishers of imu and joint_states and the first messages; follow
    ``clock`` when it is published; ``active``: answer every sample with 0 V from now on,
    unless our balance_controller runs. Returns whether the node clock is sim time and
    whether the balance_controller is in the way."""
    wall_end = time.monotonic() + wall_limit
    while time.monotonic() < wall_end and not (node.count_publishers('imu') and
                                               node.count_publishers('joint_states')):
        ros.spin_once(0.02)
    sim = node.count_publishers('clock') > 0
    if sim:
        node.set_parameters([Parameter('use_sim_time', value=True)])
    fighting = active and 'balance_controller' in node.graph().our_nodes
    if active and not fighting:   # wheels off the ground, confirmed: 0 V until the pulses
        node.command = (0.0, 0.0)
    node.imu_rows.clear(), node.joint_rows.clear()
    while time.monotonic() < wall_end and not (node.imu_rows and node.joint_rows and
                                               (not sim or node.now() > 0)):
        ros.spin_once(0.02)
    node.imu_rows.clear(), node.joint_rows.clear()      # start on the node clock's base
    return sim, fighting


def _pulses(ros, node: DoctorNode, s: DoctorSettings) -> list[Pulse]:
    wall = 5.0                                  # wall s at most per phase
    out = []
    for wheel in (0, 1):
        node.command, node.command_start = (0.0, 0.0), None
        first = len(node.joint_rows)
        _spin_for(ros, node, _PRE, wall)
        cmd = [0.0, 0.0]
        cmd[wheel] = s.volts
        node.command, node.command_start = tuple(cmd), None
        _spin_for(ros, node, PULSE_TIME, wall)
        start = node.command_start if node.command_start is not None else node.now()
        end = node.now()
        node.command = (0.0, 0.0)
        _, joints = node.streams()
        recv, stamp = joints.recv[first:], joints.stamp[first:]
        keep = recv < end
        # the samples' own spacing (stamps), on the node clock's base (arrival)
        aligned = stamp + int(np.median(recv - stamp)) if len(recv) else stamp
        out.append(Pulse(wheel, s.volts, start, end, aligned[keep],
                         joints.data[first:][keep]))
        _spin_for(ros, node, _SETTLE, wall)
    node.command = None
    return out


def run_doctor(ros, node: DoctorNode, s: DoctorSettings,
               prompt: Callable[[str, str], None] | None = None) -> dict:
    """The phases on ``node`` in session ``ros``; returns ``{'checks': [Check, ...],
    'use_sim_time': bool, 'counts': {...}}``.

    ``prompt(phase, text)`` is called when the user must act: ``'tilt'`` at the start of
    the tilt by hand (passive runs). The active run's confirmation is the caller's, before.
    """
    sim, fighting = _discover(ros, node, s.active, s.discovery)
    wall = 3 * s.duration + 5.0
    start = node.now()
    _spin_for(ros, node, s.duration, wall)
    rest_end = node.now()
    imu, joints = node.streams()
    graph = node.graph()
    checks = topic_checks(graph, imu, joints, s.duration)
    checks += stream_checks(imu, joints, s.sensor_rate, sim, s.stamp_tolerance)
    rest = imu.window(start, rest_end)
    checks += rest_checks(rest, s.gravity)
    if fighting:
        checks.append(Check('wheel_mapping', False, None, 'balance_controller is running: '
                            'its wheel_cmd would fight the pulses; none sent',
                            'stop the balance_controller (and the loop) for --active'))
    elif s.active:
        pulses = _pulses(ros, node, s)
        checks += wheel_checks(pulses, s.model_ab, s.delay_margin_ms, s.threshold)
    elif len(rest):                 # no imu at rest: nothing to judge a tilt against
        if prompt is not None:
            prompt('tilt', TILT_PROMPT)
        tilt_start = node.now()
        _spin_for(ros, node, TILT_TIME, 3 * TILT_TIME + 5.0)
        imu, _ = node.streams()
        checks += tilt_checks(rest, imu.window(tilt_start, node.now()))
    return {'checks': checks, 'use_sim_time': sim,
            'counts': {'imu': len(node.imu_rows), 'joint_states': len(node.joint_rows)}}
