"""One runner per ROS domain and namespace on this host: a lock file, not DDS discovery.

Two ``mip run`` on one domain and namespace would mix two plants' samples on the same
topics. The runner's :class:`~mip_control.ros.director.Director` looks for another
``plant_sim`` in the graph before it unpauses its plant, but discovering a participant that
is already running takes a while (up to a few tenths of a second with
:mod:`mip_control.ros.dds`'s announcements), so a graph check alone can let a second short
run through. Runners on this host (discovery is ``LOCALHOST`` unless the user chose
otherwise) therefore also hold an advisory ``flock`` on a file named after the domain
and namespace: taken or refused at once, and released by the kernel when the process ends,
even by SIGKILL. No rclpy here.
"""
from __future__ import annotations

import fcntl
import os
import random
import tempfile
from pathlib import Path

__all__ = ['RunLock', 'claim_run', 'conflict_message']


def conflict_message(namespace: str, domain: str, holder: str = 'another plant_sim') -> str:
    """The one-line refusal (the same for the lock and the graph check)."""
    ns = '/' + namespace.strip('/')
    return (f'{holder} already runs in namespace {ns} on ROS_DOMAIN_ID {domain}: give this '
            f'run its own --namespace, or another ROS_DOMAIN_ID')


class RunLock:
    """An exclusive, non-blocking claim of ``(domain, namespace)`` by this process.

    Parameters
    ----------
    domain : str
        The ``ROS_DOMAIN_ID``.
    namespace : str
        The robot's namespace (``''`` is the root namespace).
    directory : path-like, optional
        Where the lock files live; default ``<tmp>/mip_balance-<uid>``.

    Used as a context manager (``with claim_run(...):``) a held lock is released on exit.
    """

    def __init__(self, domain: str, namespace: str = '', directory: str | Path | None = None):
        self.domain, self.namespace = str(domain), '/' + namespace.strip('/')
        base = Path(directory) if directory is not None else (
            Path(tempfile.gettempdir()) / f'mip_balance-{os.getuid()}')
        name = 'domain{}{}.lock'.format(self.domain, self.namespace.replace('/', '%'))
        self.path = base / name
        self._fd: int | None = None

    def acquire(self) -> bool:
        """Take the lock; False (and nothing held) if another process has it."""
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        os.ftruncate(fd, 0)
        os.write(fd, f'{os.getpid()}\n'.encode())
        self._fd = fd
        return True

    def holder(self) -> str:
        """Who holds the lock, as the file says (``'mip run (pid N)'``), for messages."""
        try:
            pid = self.path.read_text().split()[0]
        except (OSError, IndexError):
            return 'another mip run'
        return f'another mip run (pid {pid})'

    def release(self) -> None:
        """Give the lock back (also done by the kernel when the process ends)."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def claim_run(namespace: str = '', *, pick_domain: bool = False,
              directory: str | Path | None = None) -> RunLock:
    """Claim ``$ROS_DOMAIN_ID`` and ``namespace`` for this run.

    With ``pick_domain`` (the runner chose the domain itself: the user set none) a taken
    domain is swapped for another random one in 20..90 (``ROS_DOMAIN_ID`` is updated);
    otherwise a taken one raises.

    Raises
    ------
    RuntimeError
        :func:`conflict_message`, naming the holder's pid.
    """
    for _ in range(71):
        domain = os.environ.get('ROS_DOMAIN_ID', '0')
        lock = RunLock(domain, namespace, directory)
        if lock.acquire():
            return lock
        if not pick_domain:
            raise RuntimeError(conflict_message(namespace, domain, lock.holder()))
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(20, 90))
    raise RuntimeError(f'no free ROS_DOMAIN_ID in 20..90 for namespace /{namespace.strip("/")}'
                       ': set ROS_DOMAIN_ID')
