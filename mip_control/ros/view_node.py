"""Node ``mip_view``: the project's topics into the Foxglove live view, and a client's
commands back into the graph.

Subscribes ``ground_truth/odom``, ``odom``, ``cmd_vel``, ``wheel_cmd`` and ``diagnostics``
(the balance controller's safety state) and feeds a
:class:`~mip_control.view.foxglove_view.FoxgloveView`: each message is only kept, and a
ground-truth sample the view wants (``FoxgloveView.wants``: at most 60 a wall second) is
converted with the latest of the others. A client's ``cmd_vel`` and its service calls
(``balance_controller/arm``, ``plant_sim/reset``) arrive on the server's threads; they
are queued and handled on the executor by a steady timer, so rclpy is only ever called
from the executor. A ``cmd_vel`` goes to ``drive(speed, yaw_rate)``: by
default this node's own ``cmd_vel`` publisher, once per client message (the
controllers' ``cmd_vel_timeout`` and limits apply as to any publisher).

The ``cmd_vel`` signal shows the command as sent and as the controllers obey it: the
effective command is zero once the last one is older than ``cmd_vel_timeout`` (their
watchdog). ``cmd_vel`` is taken with each ground-truth sample, never dispatched per message
(:class:`~mip_control.ros.cmd_vel.CmdVelInbox`), so a flood of it cannot hold up the view.
"""
from __future__ import annotations

import queue
import threading
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from mip_control.conventions import WHEEL_JOINTS
from mip_control.parameters.tables import CMD_VEL_TIMEOUT, STAMP_TOLERANCE
from mip_control.ros.cdr import CdrError, OdomFields, read_joint_state, read_odometry, stamp_of
from mip_control.ros.cmd_vel import CmdVelInbox
from mip_control.ros.diagnostics import ThrottledWarning, status_values
from mip_control.ros.messages import cmd_vel_message
from mip_control.ros.qos import COMMAND_QOS, DIAGNOSTICS_DEPTH, SENSOR_QOS
from mip_control.view.foxglove_view import FoxgloveView

__all__ = ['ViewNode', 'SERVICE_TIMEOUT']

SERVICE_TIMEOUT = 5.0      # wall s a Foxglove service call waits for the ROS service
_INBOX_PERIOD = 0.02       # wall s between looks at the server's queue


def _odom(f: OdomFields):
    v, phi, _, delta, yaw_rate = f.state()
    return (f.X, f.Y, delta, phi, v, yaw_rate)


class ViewNode(Node):
    """The live view's ROS side (module docstring).

    Parameters
    ----------
    view_options : dict
        Keyword arguments of :class:`FoxgloveView` (geometry, limit, unit, host, port...).
    drive : callable, optional
        ``drive(speed, yaw_rate)`` for a client's ``cmd_vel`` (called on the executor);
        default: publish it on ``cmd_vel``.
    stamped : bool
        ``cmd_vel`` is geometry_msgs/TwistStamped (``cmd_vel_stamped``).
    subscribe : bool
        Subscribe the topics of :attr:`callbacks` (default); without, another node that
        subscribes them anyway hands their messages over (``Director.listen``), which
        spares the loop a second deserialisation of each.
    cmd_vel_timeout : (float, float)
        The controllers' ``cmd_vel_timeout`` (s; 0: none) of the speed and of the yaw
        rate, for the effective command.
    """

    def __init__(self, view_options: dict, *, drive: Callable[[float, float], None] | None = None,
                 stamped: bool = False, subscribe: bool = True,
                 cmd_vel_timeout: tuple[float, float] = (CMD_VEL_TIMEOUT.default,) * 2,
                 **kwargs):
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._latest = dict.fromkeys(('odom', 'cmd_vel', 'wheel_cmd', 'safety'))
        # the server first: a busy port fails before any ROS entity exists
        self.view = FoxgloveView(**view_options, on_cmd_vel=self._queue_cmd_vel,
                                 call_service=self._queue_call)
        kwargs.setdefault('parameter_overrides', [Parameter('use_sim_time', value=True)])
        try:
            super().__init__('mip_view', **kwargs)
        except BaseException:
            self.view.close()
            raise
        self._stamped = stamped
        self._timeouts = tuple(float(t) for t in cmd_vel_timeout)
        self._truth_ns = 0                 # stamp of the last ground-truth sample
        twist = TwistStamped if stamped else Twist
        self._cmd_pub = None
        if drive is None:
            self._cmd_pub = self.create_publisher(twist, 'cmd_vel', COMMAND_QOS)
            drive = self._publish_cmd_vel
        self._drive = drive
        self._ros_services = {'balance_controller/arm': (self.create_client(
            SetBool, 'balance_controller/arm'), SetBool.Request),
            'plant_sim/reset': (self.create_client(Trigger, 'plant_sim/reset'),
                                Trigger.Request)}
        self._inbox_cmd_vel = None
        if subscribe:           # odom, truth and wheel_cmd as bytes (mip_control.ros.cdr)
            for topic, (kind, qos) in {'ground_truth/odom': (Odometry, SENSOR_QOS),
                                       'odom': (Odometry, COMMAND_QOS),
                                       'wheel_cmd': (JointState, COMMAND_QOS)}.items():
                self.create_subscription(kind, topic, self.callbacks[topic], qos, raw=True)
            self._inbox_cmd_vel = CmdVelInbox(
                self, None, stamped, self._take_cmd_vel, lambda: max(self._timeouts),
                int(STAMP_TOLERANCE.default * 1e9), ThrottledWarning(self))
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                 DIAGNOSTICS_DEPTH)
        self.create_timer(_INBOX_PERIOD, self._drain,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def destroy_node(self):
        """Stop the server, then the node."""
        self.view.close()
        if self._inbox_cmd_vel is not None:
            self._inbox_cmd_vel.close()
        super().destroy_node()

    # -- graph -> view -------------------------------------------------------------------
    @property
    def callbacks(self) -> dict:
        """``{topic: callback(msg)}`` of the topics the view shows (diagnostics aside)."""
        return {'ground_truth/odom': self._on_truth, 'odom': self._on_estimate,
                'cmd_vel': self._on_cmd_vel, 'wheel_cmd': self._on_wheel}

    def _on_truth(self, msg: bytes) -> None:
        """Each ground-truth sample may go out: then convert it and the latest others."""
        try:
            self._truth_ns = stamp_of(msg)
        except CdrError:
            return                       # not ours to judge: the nodes warn about it
        if self._inbox_cmd_vel is not None:
            self._inbox_cmd_vel.take(self._truth_ns * 1e-9, self._truth_ns)
        if not self.view.wants():
            return
        latest = self._latest
        estimate, wheel = latest['odom'], latest['wheel_cmd']
        command = self.effective_command(self._truth_ns)
        try:
            truth = read_odometry(msg)
            if estimate is not None:
                estimate = _odom(read_odometry(estimate))
            if wheel is not None:
                joints = read_joint_state(wheel)
                effort = dict(zip(joints.name, joints.effort))
                wheel = tuple(effort.get(j, float('nan')) for j in WHEEL_JOINTS)
        except CdrError:
            return                       # not ours to judge: the nodes warn about it
        self.view.update(truth.stamp_ns, _odom(truth), estimate, command, wheel,
                         latest['safety'])

    def _on_estimate(self, msg: bytes) -> None:
        self._latest['odom'] = msg

    def _on_cmd_vel(self, msg) -> None:
        """A ``cmd_vel`` message handed over (``Director.listen``), arriving now."""
        twist = getattr(msg, 'twist', msg)
        self._take_cmd_vel((twist.linear.x, twist.angular.z), self._truth_ns * 1e-9)

    def _take_cmd_vel(self, value: tuple[float, float], now: float) -> bool:
        self._latest['cmd_vel'] = (now, *value)
        return True

    def effective_command(self, t_ns: int) -> tuple[float, float, float, float] | None:
        """``(speed, yaw_rate)`` last sent and as the controllers obey it at ``t_ns``:
        zero once older than their ``cmd_vel_timeout``; ``None`` before any."""
        if self._latest['cmd_vel'] is None:
            return None
        t, speed, yaw_rate = self._latest['cmd_vel']
        age = t_ns * 1e-9 - t
        held = [timeout <= 0 or age <= timeout for timeout in self._timeouts]
        return (speed, yaw_rate, speed if held[0] else 0.0, yaw_rate if held[1] else 0.0)

    def _on_wheel(self, msg: bytes) -> None:
        self._latest['wheel_cmd'] = msg

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        values = status_values(msg, 'balance_controller')
        if values is not None:
            self._latest['safety'] = (values.get('state', ''), values.get('reason', ''))

    # -- view -> graph (the server's threads queue, the executor handles) ----------------
    def _queue_cmd_vel(self, speed: float, yaw_rate: float) -> None:
        self._inbox.put(('cmd_vel', speed, yaw_rate))

    def _queue_call(self, name: str, request: dict) -> dict:
        done, answer = threading.Event(), {}
        self._inbox.put(('call', name, request, done, answer))
        if not done.wait(SERVICE_TIMEOUT):
            return {'success': False, 'message': f'{name}: no answer within '
                                                 f'{SERVICE_TIMEOUT:g} s'}
        return answer

    def _publish_cmd_vel(self, speed: float, yaw_rate: float) -> None:
        stamp = self.get_clock().now().to_msg() if self._stamped else None
        self._cmd_pub.publish(cmd_vel_message(speed, yaw_rate, stamp))

    def _drain(self) -> None:
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            if item[0] == 'cmd_vel':
                self._drive(item[1], item[2])
            else:
                self._call(*item[1:])

    def _call(self, name: str, request: dict, done: threading.Event, answer: dict) -> None:
        client, request_type = self._ros_services[name]
        if not client.service_is_ready():
            answer.update(success=False, message=f'{client.srv_name} is not available')
            return done.set()
        ros_request = request_type()
        if 'data' in request:
            ros_request.data = bool(request['data'])

        def finished(future):
            result = future.result()
            answer.update(success=bool(result.success), message=str(result.message))
            done.set()

        client.call_async(ros_request).add_done_callback(finished)
