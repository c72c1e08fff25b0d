"""One ROS 2 lifecycle for every process and test: init, executor, signals, spin, shutdown.

:class:`RosSession` is a context manager around rclpy's own steps, used by each node's
``main()`` (:func:`run_node`), by ``mip run``, ``mip record``, ``mip teleop``, ``mip
identify --experiment`` and by the tests:

- ``rclpy.init`` on a context of its own (or the caller's), with rclpy's signal
  handlers off: SIGINT and SIGTERM only set a flag, so a signal never lands inside a
  callback (a publish in flight on a context being shut down fails inside rclpy);
- one executor (``'events'``: ``rclpy.experimental.EventsExecutor``, the fastest here;
  or ``'single'``), to which :meth:`add` gives the nodes;
- :meth:`spin_until` spins until a predicate holds, with a wall-clock bound, a progress
  callback and a caller's health check; a signal ends it with ``KeyboardInterrupt``
  (between callbacks), a context shut down from elsewhere with
  ``ExternalShutdownException``;
- on exit the nodes are destroyed in reverse order, the executor and the context shut
  down and the previous signal handlers restored, whatever ended the block.
"""
from __future__ import annotations

import signal
import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mip_control.config import check_sections
from mip_control.parameters.files import params_file_sections
from mip_control.parameters.spec import ParameterError
from mip_control.ros.dds import apply_dds_defaults

__all__ = ['EXECUTORS', 'make_executor', 'RosSession', 'run_node', 'params_files',
           'node_usage', 'wants_help']

EXECUTORS = ('events', 'single')


def make_executor(kind: str = 'events', context=None):
    """Executor by name: ``'events'`` (rclpy.experimental.EventsExecutor) or ``'single'``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")


class RosSession:
    """Context manager for one rclpy lifecycle (module docstring).

    Parameters
    ----------
    args : list of str, optional
        Command line for ``rclpy.init`` (``--ros-args ...``); default ``sys.argv``.
    context : rclpy.context.Context, optional
        An already initialised context to use (a test's); it is not shut down on exit.
    domain_id : int, optional
        ROS domain of a context created here.
    executor : {'events', 'single'}
    signals : bool
        Catch SIGINT/SIGTERM (default). Off for a session inside another one.
    """

    def __init__(self, args: Sequence[str] | None = None, *, context: Context | None = None,
                 domain_id: int | None = None, executor: str = 'events',
                 signals: bool = True):
        self._args = None if args is None else list(args)
        self._own = context is None
        self.context = Context() if context is None else context
        self._domain_id = domain_id
        self._kind = executor
        self._signals = signals
        self._previous: dict = {}
        self.signal: int | None = None
        self.nodes: list[Node] = []
        self.executor = None

    # -- lifecycle ---------------------------------------------------------------------
    def __enter__(self) -> 'RosSession':
        if self._signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        try:
            if self._own:
                kw = {} if self._domain_id is None else {'domain_id': self._domain_id}
                rclpy.init(args=self._args, context=self.context,
                           signal_handler_options=SignalHandlerOptions.NO, **kw)
            self.executor = make_executor(self._kind, self.context)
        except BaseException:
            self._restore()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            for node in reversed(self.nodes):
                node.destroy_node()
            self.nodes.clear()
            if self.executor is not None:
                self.executor.shutdown()
        finally:
            if self._own:
                rclpy.try_shutdown(context=self.context)
            self._restore()

    def _on_signal(self, signum, frame) -> None:
        self.signal = signum

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    # -- nodes and spinning ------------------------------------------------------------
    def add(self, *nodes: Node) -> None:
        """Give nodes to the executor; they are destroyed when the session ends."""
        for node in nodes:
            self.executor.add_node(node)
            self.nodes.append(node)

    @property
    def interrupted(self) -> bool:
        """A SIGINT/SIGTERM arrived."""
        return self.signal is not None

    def spin_once(self, timeout: float = 0.05) -> None:
        """Run at most one round of ready callbacks (raises on a signal or shutdown)."""
        if self.signal is not None:
            raise KeyboardInterrupt(signal.Signals(self.signal).name)
        if not self.context.ok():
            raise ExternalShutdownException()
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, done: Callable[[], bool], *, wall_timeout: float | None = None,
                   check: Callable[[], None] | None = None,
                   progress: Callable[[float], None] | None = None,
                   progress_period: float = 1.0, poll: float = 0.05) -> float:
        """Spin until ``done()``; return the wall seconds it took.

        Parameters
        ----------
        done : callable
            Checked after every round of callbacks.
        wall_timeout : float, optional
            Raise ``TimeoutError`` after this many wall seconds.
        check : callable, optional
            Called every round; raises to stop (e.g. a node process died).
        progress : callable, optional
            ``progress(elapsed)`` once per ``progress_period`` wall seconds.

        Raises
        ------
        KeyboardInterrupt
            On SIGINT/SIGTERM (when the session catches signals).
        TimeoutError, ExternalShutdownException
        """
        start = time.monotonic()
        next_progress = start + progress_period
        while not done():
            self.spin_once(poll)
            now = time.monotonic()
            if check is not None:
                check()
            if wall_timeout is not None and now - start > wall_timeout:
                raise TimeoutError(f'not done after {wall_timeout:g} s of wall time')
            if progress is not None and now >= next_progress:
                next_progress = now + progress_period
                progress(now - start)
        return time.monotonic() - start

    def spin(self) -> None:
        """Spin until a signal or an external shutdown ends the session (returns then)."""
        try:
            self.spin_until(lambda: False, poll=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths of a ROS command line (after ``--ros-args``)."""
    argv = list(argv)
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']


def wants_help(argv: Sequence[str]) -> bool:
    """``-h`` or ``--help`` among the program's own arguments (before ``--ros-args``)."""
    own = list(argv)[1:]
    if '--ros-args' in own:
        own = own[:own.index('--ros-args')]
    return '-h' in own or '--help' in own


def node_usage(executable: str, summary: str, subscribes: Sequence[str],
               publishes: Sequence[str], services: Sequence[str] = ()) -> str:
    """The ``--help`` text of a node executable: what it is, its topics, how to give it
    parameters and where they are documented."""
    lines = [f'usage: {executable} [-h] [--ros-args [--params-file FILE] '
             '[-p NAME:=VALUE ...] [-r FROM:=TO ...]]', '', summary, '',
             'topics (relative names: -r __ns:=/NS puts them in a namespace):']
    for what, names in (('subscribes', subscribes), ('publishes', publishes),
                        ('services', services)):
        if names:
            lines += [f'  {what}:'] + [f'    {n}' for n in names]
    lines += ['', 'parameters:',
              '  --ros-args --params-file FILE  a ROS 2 params file, e.g. the packaged mip.yaml',
              '      or twsbt.yaml (<prefix>/share/mip_balance/config/; `mip params --config',
              '      FILE` prints what each node gets from it); a key or a section that no',
              '      node of mip_balance reads is refused',
              '  --ros-args -p NAME:=VALUE  one parameter',
              '  every parameter with its unit, range and default: docs/parameters.md',
              '  (`mip params --markdown`)', '',
              'options:', '  -h, --help  show this help and exit', '']
    return '\n'.join(lines)


def _check_params_files(paths: Sequence[str]) -> None:
    """Read every params file (rcl's own error would be a traceback) and check them
    together as this node reads them (:func:`mip_control.config.check_sections`)."""
    merged: dict[str, dict] = {}
    for path in paths:
        for section, body in params_file_sections(path).items():
            merged.setdefault(section, {}).update(body)
    if paths:
        for note in check_sections(merged, ', '.join(paths)):
            print('warning: ' + ' '.join(note.split()), file=sys.stderr)


def run_node(factory: Callable[..., Node], args: Sequence[str] | None = None, *,
             usage: str | None = None) -> int:
    """The ``main()`` of every node: init, build, spin until a signal, clean shutdown.

    Returns the exit status: 0 after SIGINT/SIGTERM, or after printing ``usage`` for
    ``-h``/``--help``; 2 (one line on stderr) when a ``--params-file`` cannot be read,
    holds a key or section no node reads, or the node refuses its parameters
    (:class:`~mip_control.parameters.spec.ParameterError`).
    """
    argv = sys.argv if args is None else args
    if usage is not None and wants_help(argv):
        sys.stdout.write(usage)
        return 0
    apply_dds_defaults()                         # quick rediscovery (mip_control.ros.dds)
    try:
        _check_params_files(params_files(argv))
        with RosSession(args) as ros:
            ros.add(factory(context=ros.context))
            ros.spin()
    except ParameterError as exc:
        print('error: ' + ' '.join(str(exc).split()), file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0
