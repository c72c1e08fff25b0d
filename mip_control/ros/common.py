"""rclpy glue shared by the nodes: parameter declaration, diagnostics, ``main()``.

This is the only module of mip_control besides the ``*_node`` modules that imports rclpy.
"""
from __future__ import annotations

import math
import re
import signal
import sys
from typing import Any, Callable, Iterable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import (InvalidParameterTypeException, ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data

from mip_control.tools.bag import WHEEL_JOINTS as _WHEEL_JOINTS
from mip_control.tools.bag import odom_state, quaternion_yaw_pitch
from mip_control.tools.bag import stamp_ns as stamp_to_ns
from mip_control.models.base import PlantModel, make_model
from mip_control.parameters.spec import ParameterError, ParamSpec, SensorConfig, model_schema

__all__ = [
    'SENSOR_QOS', 'COMMAND_QOS', 'WHEEL_JOINTS', 'declare', 'declare_model', 'model_params',
    'diagnostic_array', 'run_node', 'make_executor', 'stamp_to_ns', 'refuse_runtime_changes',
    'odom_state', 'quaternion_yaw_pitch', 'push_message', 'ArmRequest', 'StampGate',
    'subscribe_cmd_vel', 'ThrottledWarning', 'declare_sensor_config', 'CmdVelInput',
]

SENSOR_QOS = qos_profile_sensor_data          # imu, joint_states, ground_truth/odom
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)   # odom, *_cmd, cmd_vel
WHEEL_JOINTS = list(_WHEEL_JOINTS)
_BIG = 1e12


def _descriptor(description: str, low: float | None, high: float | None,
                read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None or high is not None:
        lo = -_BIG if low is None or not math.isfinite(low) else float(low)
        hi = _BIG if high is None or not math.isfinite(high) else float(high)
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


def declare(node: Node, name: str, default: Any, description: str,
            low: float | None = None, high: float | None = None,
            read_only: bool = False) -> Any:
    """Declare one parameter with a descriptor and return its value.

    A wrong type in the params file becomes a :class:`ParameterError` naming it.
    """
    try:
        node.declare_parameter(name, default, _descriptor(description, low, high, read_only))
    except InvalidParameterTypeException as exc:
        raise ParameterError(f"parameter '{name}': wrong type ({exc}); expected "
                             f'{type(default).__name__} like {default!r}') from None
    except rclpy.exceptions.InvalidParameterValueException as exc:
        raise ParameterError(f"parameter '{name}': {exc}") from None
    return node.get_parameter(name).value


def _declare_spec(node: Node, spec: ParamSpec):
    # read-only: the model and every design made from it are built at start-up
    if spec.kind is str:
        ptype = Parameter.Type.STRING
        desc = ParameterDescriptor(description=spec.description, read_only=True)
    else:
        ptype = Parameter.Type.DOUBLE
        desc = _descriptor(spec.description, spec.low, spec.high, read_only=True)
    try:
        node.declare_parameter(spec.name, spec.default if spec.default is not None else ptype,
                               desc)
        return node.get_parameter(spec.name).value
    except InvalidParameterTypeException as exc:
        raise ParameterError(f"parameter '{spec.name}' must be a "
                             f"{'string' if spec.kind is str else 'floating-point number'} "
                             f'(write 23.0, not 23): {exc}') from None
    except rclpy.exceptions.InvalidParameterValueException as exc:
        got = re.search(r'value: (.*?): ' + re.escape(spec.name), str(exc))
        raise ParameterError(
            f"parameter '{spec.name}' = {got.group(1) if got else '?'} is out of range "
            f"[{spec.low:g}, {spec.high:g}]{' (must be > 0)' if spec.positive else ''}: "
            f'{spec.description}') from None
    except ParameterUninitializedException:
        return None


def model_params(node: Node) -> dict[str, Any]:
    """Declare ``model`` and the selected model's physical parameters; return them raw."""
    model = declare(node, 'model', 'mip', "dynamic model: 'mip' (document 000) or "
                    "'twsbt' (document 003)", read_only=True)
    schema = model_schema(model, 'parameters')
    values = {'model': model}
    for spec in schema:
        if spec.name == 'model':
            continue
        value = _declare_spec(node, spec)
        if value is not None:
            values[spec.name] = value
    return values


def declare_sensor_config(node: Node) -> SensorConfig:
    """Declare the ``sensors.*`` group (from ``/**`` of the params file); return it."""
    d = SensorConfig()
    imu_height = declare(node, 'sensors.imu_height', d.imu_height,
                         'IMU height above the wheel axis along body z (m)', -10.0, 10.0)
    gyro_std = declare(node, 'sensors.gyro_noise_std', d.gyro_noise_std,
                       'gyro white noise std per sample, each axis (rad/s)', 0.0, 100.0)
    acc_std = declare(node, 'sensors.accel_noise_std', d.accel_noise_std,
                      'accelerometer white noise std per sample, each axis (m/s^2)',
                      0.0, 1000.0)
    gyro_bias = declare(node, 'sensors.gyro_bias', list(d.gyro_bias),
                        'constant gyro bias per body axis [x, y, z] (rad/s)')
    acc_bias = declare(node, 'sensors.accel_bias', list(d.accel_bias),
                       'constant accelerometer bias per body axis [x, y, z] (m/s^2)')
    rw = declare(node, 'sensors.gyro_bias_random_walk', d.gyro_bias_random_walk,
                 'gyro bias random walk (rad/s per sqrt(s)); 0 = constant', 0.0, 100.0)
    ticks = declare(node, 'sensors.encoder_ticks_per_rev', d.encoder_ticks_per_rev,
                    'encoder counts per wheel revolution (0 = no quantisation)', 0.0, 1e9)
    latency = declare(node, 'sensors.latency', d.latency,
                      'measurement delay (s), rounded to whole sample periods', 0.0, 10.0)
    for name, value in (('sensors.gyro_bias', gyro_bias), ('sensors.accel_bias', acc_bias)):
        if len(value) != 3 or not all(math.isfinite(v) for v in value):
            raise ParameterError(f"parameter '{name}' must be 3 finite numbers, got "
                                 f'{list(value)}')
    return SensorConfig(imu_height, gyro_std, acc_std, tuple(gyro_bias), tuple(acc_bias),
                        rw, ticks, latency)


def declare_model(node: Node) -> PlantModel:
    """Declare, validate and build the node's model; raises :class:`ParameterError`."""
    raw = model_params(node)
    return make_model(raw, 'parameters')


def refuse_runtime_changes(node: Node, allowed=('use_sim_time',)):
    """On-set callback for a node whose parameters only take effect at start-up."""
    def check(params):
        fixed = [p.name for p in params if p.name not in allowed]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)}: read at start-up only; restart the node to change"))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(check)


def diagnostic_array(node: Node, level: int, message: str,
                     values: dict[str, Any] | Iterable[tuple[str, Any]] = ()
                     ) -> DiagnosticArray:
    """One-status ``DiagnosticArray`` named ``mip_balance/<node>``, stamped now."""
    status = DiagnosticStatus(level=bytes([level]) if isinstance(level, int) else level,
                              name=f'mip_balance/{node.get_name()}', message=message,
                              hardware_id=node.get_fully_qualified_name())
    items = values.items() if isinstance(values, dict) else values
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in items]
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = node.get_clock().now().to_msg()
    return arr


def make_executor(kind: str = 'events', context=None):
    """Executor by name: 'events' (rclpy.experimental.EventsExecutor) or 'single'."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def run_node(factory: Callable[..., Node], args: list[str] | None = None) -> int:
    """The ``main()`` of every node: init, build, spin, clean shutdown.

    SIGINT and SIGTERM only set a flag: the spin loop ends between callbacks, then the
    node is destroyed and the context shut down, so no callback ever runs into a context
    that is going away (with rclpy's own handlers a publish in flight failed inside
    rclpy now and then, exit status 1). A :class:`ParameterError` while building stops
    the node with one readable line on stderr and exit status 2.
    """
    stop: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = factory()
        executor = make_executor('events')
        executor.add_node(node)
        # EventsExecutor.spin() of rclpy 7.1 fires no timers and never returns on a
        # signal (measured); spin_once in a loop does both
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except ParameterError as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def subscribe_cmd_vel(node: Node, stamped: bool, callback: Callable[[Any], None]):
    """Subscribe ``cmd_vel`` as Twist, or TwistStamped when ``stamped``; ``callback(twist)``."""
    from geometry_msgs.msg import Twist, TwistStamped
    if stamped:
        return node.create_subscription(TwistStamped, 'cmd_vel',
                                        lambda m: callback(m.twist), COMMAND_QOS)
    return node.create_subscription(Twist, 'cmd_vel', callback, COMMAND_QOS)


def push_message(node: Node, push):
    """``disturbance`` message for a scenario push ``(force_x N, torque_y, torque_z N m)``."""
    from geometry_msgs.msg import WrenchStamped
    w = WrenchStamped()
    w.header.stamp = node.get_clock().now().to_msg()
    w.header.frame_id = 'base_link'
    w.wrench.force.x, w.wrench.torque.y, w.wrench.torque.z = (float(v) for v in push)
    return w


class ArmRequest:
    """Non-blocking, retried call of ``balance_controller/arm`` from a timer callback.

    Call :meth:`poll` every tick until it returns True: it sends the request once the
    service is there, waits for the answer without blocking, and sends again after a
    refusal. ``result`` keeps the last answer.
    """

    def __init__(self, node: Node, service: str = 'balance_controller/arm'):
        from std_srvs.srv import SetBool
        self._request = SetBool.Request
        self.node = node
        self.client = node.create_client(SetBool, service)
        self.future = None
        self.result = None

    def poll(self, arm: bool) -> bool:
        """Advance the request; True once the controller accepted it."""
        if self.future is None:
            if not self.client.service_is_ready():
                self.node.get_logger().info(f'waiting for {self.client.srv_name}',
                                            throttle_duration_sec=2.0)
                return False
            self.future = self.client.call_async(self._request(data=arm))
            return False
        if not self.future.done():
            return False
        self.result = self.future.result()
        self.future = None
        if self.result is None or not self.result.success:
            self.node.get_logger().warning(
                f"{'arm' if arm else 'disarm'} refused: "
                f"{self.result.message if self.result else 'no response'}; retrying",
                throttle_duration_sec=1.0)
            return False
        return True


class StampGate:
    """Per-stamp bookkeeping of a lockstep stage (odom in, one command out).

    :meth:`accept` returns the period since the previous stamp for a new stamp, and
    ``None`` for an older one or for a repeat -- a repeat (the plant re-sending a sample
    nobody answered) is answered again with the last message given to :meth:`sent`.
    """

    def __init__(self, publisher, default_dt: float):
        self.publisher = publisher
        self.default_dt = default_dt
        self.last_stamp: int | None = None
        self.last_msg = None

    def accept(self, stamp: int) -> float | None:
        if stamp == self.last_stamp:
            if self.last_msg is not None:
                self.publisher.publish(self.last_msg)
            return None
        if self.last_stamp is not None and stamp < self.last_stamp:
            return None
        dt = self.default_dt if self.last_stamp is None else (stamp - self.last_stamp) * 1e-9
        self.last_stamp = stamp
        return dt

    def sent(self, msg):
        """Publish the answer to the accepted stamp and keep it for repeats."""
        self.last_msg = msg
        self.publisher.publish(msg)


class CmdVelInput:
    """One ``cmd_vel`` component of a controller, declared, subscribed and shaped.

    Declares ``<limit_name>``, ``<rate_name>``, ``cmd_vel_timeout`` and ``cmd_vel_stamped``,
    subscribes ``cmd_vel`` (Twist, or TwistStamped), drops NaN/inf with a throttled warning
    and keeps a :class:`~mip_control.controller.CommandFilter` (:attr:`filter`). Its time
    base is the controller's: the last odom stamp given to :meth:`step` (the node clock
    before any), so the timeout and the ramp run on one clock.

    Parameters
    ----------
    node : Node
    component : str
        ``'linear.x'`` or ``'angular.z'``.
    limit, rate : (name, default, unit)
        The magnitude limit and the slope limit of the reference.
    warn : callable
        Throttled warning (:class:`ThrottledWarning`).
    """

    def __init__(self, node: Node, component: str, limit: tuple, rate: tuple, warn):
        from mip_control.control.laws import CommandFilter
        (limit_name, limit_default, unit), (rate_name, rate_default, rate_unit) = limit, rate
        max_value = declare(node, limit_name, limit_default,
                            f'cmd_vel.{component} limit ({unit})', 0.0, None)
        max_rate = declare(node, rate_name, rate_default,
                           f'reference slope limit ({rate_unit})', 0.0, None)
        timeout = declare(node, 'cmd_vel_timeout', 0.5, 'cmd_vel older than this (s) ramps '
                          'to zero; 0 disables', 0.0, None)
        stamped = declare(node, 'cmd_vel_stamped', False, 'cmd_vel is TwistStamped',
                          read_only=True)
        self.node = node
        self.component = component
        self.filter = CommandFilter(max_value, max_rate, timeout)
        self.time: float | None = None
        self._attributes = {limit_name: 'max_value', rate_name: 'max_rate',
                            'cmd_vel_timeout': 'timeout'}
        self._warn = warn
        group, axis = component.split('.')
        self._read = lambda twist: getattr(getattr(twist, group), axis)
        subscribe_cmd_vel(node, stamped, self._on_twist)

    def now(self) -> float:
        """The controller's time base (s)."""
        if self.time is None:
            return self.node.get_clock().now().nanoseconds * 1e-9
        return self.time

    def _on_twist(self, twist):
        value = self._read(twist)
        if not self.filter.set_target(value, self.now()):
            self._warn(f'cmd_vel.{self.component} = {value} is not finite: ignored')

    def step(self, stamp: float, dt: float) -> float:
        """Shaped reference for the odom sample stamped ``stamp`` (s)."""
        self.time = stamp
        return self.filter.step(stamp, dt)

    def apply(self, params):
        """Post-set: take this input's parameter changes."""
        for p in params:
            if p.name in self._attributes:
                setattr(self.filter, self._attributes[p.name], p.value)


class ThrottledWarning:
    """Count dropped messages and warn at most once per ``period`` seconds of node time."""

    def __init__(self, node: Node, period: float = 5.0):
        self.node = node
        self.period = period
        self.count = 0

    def __call__(self, text: str):
        self.count += 1
        self.node.get_logger().warning(f'{text} (dropped {self.count} so far)',
                                       throttle_duration_sec=self.period)
