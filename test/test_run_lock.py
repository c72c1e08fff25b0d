"""The run lock: one runner per domain and namespace on this host (no ROS)."""
import os
import subprocess
import sys

import pytest

from mip_control.ros.run_lock import RunLock, claim_run


def test_a_second_claim_of_the_same_domain_and_namespace_is_refused_and_names_the_holder(
        tmp_path, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '17')
    first = claim_run('', directory=tmp_path)
    try:
        with pytest.raises(RuntimeError) as err:
            claim_run('/', directory=tmp_path)
        message = str(err.value)
        assert f'pid {os.getpid()}' in message and 'ROS_DOMAIN_ID 17' in message
        assert '--namespace' in message and 'namespace / ' in message
        beside = claim_run('robot2', directory=tmp_path)      # another namespace: free
        beside.release()
    finally:
        first.release()
    again = claim_run('', directory=tmp_path)                  # released: free again
    again.release()


def test_a_chosen_domain_moves_to_a_free_one(tmp_path, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '33')
    with claim_run('', directory=tmp_path):
        moved = claim_run('', pick_domain=True, directory=tmp_path)
        try:
            assert os.environ['ROS_DOMAIN_ID'] != '33'
            assert moved.domain == os.environ['ROS_DOMAIN_ID']
            assert 20 <= int(moved.domain) <= 90
        finally:
            moved.release()


def test_the_kernel_frees_the_lock_of_a_killed_process(tmp_path):
    code = ('import sys, time; from mip_control.ros.run_lock import RunLock; '
            f'assert RunLock("5", "", {str(tmp_path)!r}).acquire(); '
            'print("held", flush=True); time.sleep(60)')
    holder = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'held'
        lock = RunLock('5', '', tmp_path)
        assert not lock.acquire()
        assert f'pid {holder.pid}' in lock.holder()
    finally:
        holder.kill()
        holder.wait()
    lock = RunLock('5', '', tmp_path)
    assert lock.acquire()
    lock.release()

