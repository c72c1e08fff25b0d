"""Shared pytest fixtures: an isolated ROS 2 graph per test, and the repository root."""

from __future__ import annotations

import itertools
import os
import signal
from pathlib import Path

import pytest

# Ctrl-C as a terminal gives it: a suite started in the background of a non-interactive shell
# (`./dev.sh test &`, some CI runners) inherits SIGINT ignored, and so would every process
# the tests start; the tests that send SIGINT to a command (mip sweep, mip record, the nodes)
# measure what a user's Ctrl-C does. A handler here makes the children start with SIGINT at
# its default (a caught signal is reset at exec, an ignored one stays ignored).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Never talk to other machines, whatever the caller's environment says.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# The DDS defaults mip's processes use (quick rediscovery), for the tests' participants and
# the node processes they start, before any participant exists
from mip_control.ros.dds import apply_dds_defaults  # noqa: E402

apply_dds_defaults()
# A per-process default domain (20..90), so two test runs on one machine
# do not hear each other; ./dev.sh sets the same way.
os.environ.setdefault('ROS_DOMAIN_ID', str(20 + os.getpid() % 71))

# MIP_TEST_DOMAINS=LO-HI keeps this run's private domains in LO..HI, so that test runs
# started side by side (several checkouts on one machine) never share one
_DOMAIN_MIN, _DOMAIN_MAX = (int(v) for v in os.environ.get('MIP_TEST_DOMAINS', '1-101')
                            .split('-'))
# pytest-xdist workers (gw0, gw1, ...) split the range: each its own domains, its own default
_WORKER = os.environ.get('PYTEST_XDIST_WORKER', '')
if _WORKER.startswith('gw'):
    _k, _n = int(_WORKER[2:]), int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    _part = (_DOMAIN_MAX - _DOMAIN_MIN + 1) // _n
    _DOMAIN_MIN, _DOMAIN_MAX = _DOMAIN_MIN + _k * _part, _DOMAIN_MIN + (_k + 1) * _part - 1
    os.environ['ROS_DOMAIN_ID'] = str(_DOMAIN_MAX)


def pytest_configure(config):
    config.addinivalue_line(
        'markers',
        'slow: a second or more (whole node processes, long closed loops, figures); still in '
        "the default run, not in the quick tier (-m 'not slow and not faults')")
    config.addinivalue_line(
        'markers',
        'faults: fault injection (kills, signals, stalls, truncation); CI runs them, the 60 s '
        'suite target leaves them out')


def _process_domain_id() -> int | None:
    try:
        return int(os.environ['ROS_DOMAIN_ID'])
    except (KeyError, ValueError):
        return None


def _domain_ids():
    """Cycle through 1..101 from a pid-derived start, skipping the process default."""
    span = _DOMAIN_MAX - _DOMAIN_MIN + 1
    start = os.getpid() % span
    default = _process_domain_id()
    for k in itertools.count():
        candidate = _DOMAIN_MIN + (start + k) % span
        if candidate != default:
            yield candidate


_DOMAIN_ID_SOURCE = _domain_ids()


@pytest.fixture
def domain_id() -> int:
    """Return a ROS domain id (1..101) not used by any other test of this run so far."""
    return next(_DOMAIN_ID_SOURCE)


@pytest.fixture
def ros_context(domain_id):
    """Yield a private, initialised ``rclpy.context.Context`` on a fresh domain id.

    Create nodes and executors with ``context=ros_context``; the context is
    shut down after the test. rclpy is imported here so that tests of the
    pure maths modules do not need it.
    """
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def loop(ros_context, repo_root):
    """``make(config, steps, **kw)``: a lockstep :class:`ros_loop.Loop` of the four nodes on
    this test's context (``config`` a file of ``config/``), closed after the test."""
    from ros_loop import Loop
    made = []

    def make(config, steps, **kw):
        made.append(Loop(ros_context, repo_root / 'config' / config, steps, **kw))
        return made[-1]
    yield make
    for lp in made:
        lp.close()


@pytest.fixture
def repo_root() -> Path:
    """Return the root of the source tree (where setup.py is)."""
    return Path(__file__).resolve().parents[1]
