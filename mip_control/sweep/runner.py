"""Running a sweep's plan on Dask: blocks of robots, advanced in slices of sim time.

The runs of a :class:`~mip_control.sweep.plan.Plan` are split into blocks (one
:class:`~mip_sim.closed_loop.ClosedLoop` of up to ``batch`` robots each: the bigger the
block, the less each robot-step costs), and each block's run into slices of simulated time sized
to about ``chunk_seconds`` of work; a chunk is one Dask task, which takes the block as the
previous chunk left it and returns it advanced, the last one its per-robot results.
``dask.distributed`` does the rest: it places the chunks on the workers, ships a block
between them if it must, and recomputes the chunks of a worker that died from the chunk
before (the lineage), so no chunk is lost. The results do not depend on where a chunk
ran: every robot's numbers come from its own parameters and seed. The plan itself is a
task too (not scattered data, which has no lineage: the active memory manager keeps one
replica of it, and the worker holding that one may be the one that dies).

:func:`open_client` gives the client: this process (``workers=0``, one worker thread, no
network), a local cluster of ``workers`` processes on 127.0.0.1 (no dashboard), or an
existing cluster at ``scheduler`` (:class:`SchedulerUnreachable` after ``timeout``
seconds). No rclpy.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import socket
import threading
import time
import uuid
from dataclasses import dataclass

import numpy as np

from mip_control.scenario import Scenario
from mip_sim.closed_loop import ClosedLoop, RunMetrics

__all__ = ['open_client', 'run_plan', 'SweepRun', 'SchedulerUnreachable', 'block_size',
           'slice_length', 'SCHEDULER_TIMEOUT']

# the cost of one control period of a block, measured on this project's 2-core machine
# (test/bench_batch_loop.py): a fixed part and a part per robot; only used to size chunks
PERIOD_COST = 1.2e-3
LOOPBACK = '127.0.0.1'
ROBOT_STEP_COST = 1.7e-6
#: Seconds to wait for an existing scheduler to answer (distributed's own default is 30).
SCHEDULER_TIMEOUT = 5.0


class SchedulerUnreachable(ConnectionError):
    """No Dask scheduler answered at the address in time."""


@dataclass
class SweepRun:
    """What :func:`run_plan` returns.

    ``results``: ``{metric: (runs,) array}`` (NaN, or False, for runs not finished);
    ``done``: which runs finished; ``interrupted``: Ctrl-C stopped it; ``chunks``: the
    number of chunks; ``wall``: seconds; ``workers``: worker threads used.
    """

    results: dict
    done: np.ndarray
    interrupted: bool
    chunks: int
    wall: float
    workers: int


@contextlib.contextmanager
def open_client(workers: int = 0, scheduler: str | None = None,
                timeout: float = SCHEDULER_TIMEOUT):
    """A ``distributed.Client`` (module docstring); closed (and a local cluster stopped)
    on exit.

    Raises
    ------
    SchedulerUnreachable
        Nothing answered at ``scheduler`` within ``timeout`` seconds (or it is no
        scheduler address).
    """
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            _ask_scheduler(scheduler, timeout)
        except (OSError, ValueError, TypeError) as exc:
            reason = ' '.join(str(exc).split()) or type(exc).__name__
            raise SchedulerUnreachable(f'no Dask scheduler at {scheduler}: {reason}') from None
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            reason = ' '.join(str(exc).split()) or type(exc).__name__
            raise SchedulerUnreachable(f'no Dask scheduler answered at {scheduler} within '
                                       f'{timeout:g} s ({reason})') from None
        with client:
            yield client
        return
    # every socket on loopback: the scheduler's and the workers' HTTP servers (health
    # routes; no dashboard) on 127.0.0.1 at a free port, the workers' comms on 127.0.0.1
    # (or in this process, inproc://)
    local = dict(threads_per_worker=1, memory_limit=0, dashboard_address=None,
                 # not the cancelled chunks, nor the closed connections, of a Ctrl-C (a chunk
                 # that fails raises in the client)
                 silence_logs=logging.CRITICAL,
                 worker_dashboard_address=f'{LOOPBACK}:0',
                 scheduler_kwargs={'dashboard': False, 'dashboard_address': f'{LOOPBACK}:0'})
    if workers <= 0:
        cluster = LocalCluster(n_workers=1, processes=False, **local)
    else:
        with _ctrl_c_to_this_process_only():
            cluster = LocalCluster(n_workers=workers, processes=True, host=LOOPBACK, **local)
    with cluster:
        try:
            with Client(cluster) as client:
                yield client
        finally:
            if workers <= 0:
                _leave_running_chunks(cluster)


def _leave_running_chunks(cluster) -> None:
    """Close the in-process worker without waiting for a chunk still running (cancelled
    by a Ctrl-C: its thread, a daemon, ends with it or with the process), which closing
    the cluster would wait for (seconds: a chunk is not interruptible)."""
    for worker in list(cluster.workers.values()):
        with contextlib.suppress(Exception):
            cluster.sync(worker.close, executor_wait=False)


def _ask_scheduler(address: str, timeout: float) -> None:
    """Ask ``address`` who it is, within ``timeout`` seconds; raise ``OSError`` (refused,
    no answer in time, not a scheduler). ``Client(address, timeout=...)`` bounds only the
    connection: a listener that never answers kept it waiting for ever (measured)."""
    from distributed.comm import connect, parse_address, parse_host_port
    scheme, location = parse_address(address)
    if scheme in ('tcp', 'tls'):           # refused: at once (distributed retries it)
        with socket.create_connection(parse_host_port(location), timeout=timeout):
            pass

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({'op': 'identity'})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        return await asyncio.wait_for(ask(), timeout)

    try:
        reply = asyncio.run(bounded())
    except (asyncio.TimeoutError, TimeoutError):
        raise TimeoutError(f'no answer within {timeout:g} s') from None
    if not isinstance(reply, dict) or reply.get('type') != 'Scheduler':
        raise OSError(f'it answers, but not as a Dask scheduler ({str(reply)[:60]})')


@contextlib.contextmanager
def _ctrl_c_to_this_process_only():
    """Worker processes started in here ignore SIGINT (a terminal's Ctrl-C reaches the
    whole process group): the sweep takes the Ctrl-C, keeps what finished and stops them.

    Ignored here, so a Ctrl-C during the start itself is not seen. Blocking it instead
    (inherited by the threads and processes started meanwhile, and delivered after) did
    not reach the workers: they caught it (measured, /proc/PID/status)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def block_size(runs: int, threads: int, batch: int) -> int:
    """Robots per block: the runs shared evenly by the worker threads, at most ``batch``."""
    blocks = max(math.ceil(runs / batch), threads)
    return max(1, math.ceil(runs / blocks))


def slice_length(robots: int, period: float, duration: float, chunk_seconds: float) -> float:
    """Sim seconds per chunk of a block of ``robots``: about ``chunk_seconds`` of work."""
    per_second = (PERIOD_COST + robots * ROBOT_STEP_COST) / period
    return min(duration, max(period, chunk_seconds / per_second))


def start_block(plan, index: np.ndarray, until: float) -> ClosedLoop:
    """The first chunk of a block: build its robots and run them to ``until``."""
    loop = ClosedLoop.from_config(plan.config, plant=[plan.plant[i] for i in index],
                                  seed=[plan.seeds[i] for i in index],
                                  overrides=plan.overrides, record=False, metrics=True,
                                  grace=plan.grace, tail=plan.tail)
    loop.drive(Scenario(plan.steps), cmd_rate=plan.cmd_rate, end=plan.duration,
               pushes=None if plan.pushes is None else plan.pushes[index])
    loop.advance(until)
    return loop


def advance_block(loop: ClosedLoop, until: float) -> ClosedLoop:
    """A later chunk: the block as the chunk before left it, run on to ``until``."""
    loop.advance(until)
    return loop


def the_plan(plan):
    """The plan as a task's result (a lost copy is recomputed from the graph)."""
    return plan


def block_results(loop: ClosedLoop) -> dict:
    """The per-robot results of a finished block."""
    return loop.metrics.results()


def run_plan(plan, client, *, batch: int = 1000, chunk_seconds: float = 1.0,
             progress: bool = True, on_chunk=None) -> SweepRun:
    """Run every run of ``plan`` on ``client``; Ctrl-C keeps the blocks that finished.

    ``on_chunk(chunks done, chunks, runs done)`` is called after each finished chunk and
    each finished block (a test hook).
    """
    from distributed import as_completed
    t0 = time.perf_counter()
    threads = max(1, sum(client.nthreads().values()))
    size = block_size(plan.runs, threads, batch)
    blocks = [np.arange(i, min(i + size, plan.runs)) for i in range(0, plan.runs, size)]
    period = 1.0 / plan.config.node_params('plant_sim')['sensor_rate']
    tag = uuid.uuid4().hex[:8]
    # a task, not client.scatter: scattered data is lost with its last replica
    plan_future = client.submit(the_plan, plan, key=f'sweep-{tag}-plan', pure=False)
    chunks, finals = [], {}
    for b, index in enumerate(blocks):
        step = slice_length(len(index), period, plan.duration, chunk_seconds)
        ends = list(np.arange(step, plan.duration, step)) + [plan.duration]
        # earlier blocks first: a block finishes before a later one starts on that worker
        # (what a Ctrl-C keeps is whole blocks)
        first = dict(pure=False, priority=-b)
        f = client.submit(start_block, plan_future, index, float(ends[0]),
                          key=f'sweep-{tag}-block{b}-chunk0', **first)
        chain = [f]
        for j, until in enumerate(ends[1:], 1):
            f = client.submit(advance_block, f, float(until),
                              key=f'sweep-{tag}-block{b}-chunk{j}', **first)
            chain.append(f)
        finals[client.submit(block_results, f, key=f'sweep-{tag}-block{b}-results',
                             **first)] = (b, chain)
        chunks.extend(chain)
    total = len(chunks)
    results = {k: np.full(plan.runs, False if v.dtype == bool else math.nan)
               for k, v in RunMetrics(1).results().items()}
    done = np.zeros(plan.runs, bool)
    bar = _progress(total, plan.kind, progress)
    finished, interrupted = 0, False
    pending = as_completed(chunks + list(finals))
    del chunks                                 # each block's chain keeps its chunks
    def keep(future):
        b, chain = finals.pop(future)
        for k, v in future.result().items():
            results[k][blocks[b]] = v
        done[blocks[b]] = True
        del chain[:]                           # the block's chunks can go

    try:
        for future in pending:
            if future in finals:
                keep(future)
                if on_chunk is not None:
                    on_chunk(finished, total, int(done.sum()))
                continue
            if future.status == 'error':       # a failed chunk raises here (a finished
                future.result()                # one stays on its worker)
            finished += 1
            bar.update(1)
            if on_chunk is not None:
                on_chunk(finished, total, int(done.sum()))
    except KeyboardInterrupt:
        interrupted = True
        for future in [f for f in finals if f.status == 'finished']:
            keep(future)                       # finished, not yet seen
        client.cancel([f for final, (_, chain) in finals.items() for f in [final, *chain]])
    finally:
        bar.close()
    return SweepRun(results, done, interrupted, total, time.perf_counter() - t0, threads)


def _progress(total: int, what: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=f'mip sweep {what}', unit='chunk',
                disable=None if enabled else True, leave=False)
