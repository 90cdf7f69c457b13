"""ground.infra.realtime: SCHED_FIFO for the calling thread inside the block, the old
policy back after it, inherited by a thread started inside and not by one started
before (the HMI's threads keep the ordinary scheduler)."""

from __future__ import annotations

import os
import threading

import pytest

from ground.infra.realtime import RealTimePriority


def _policy_of_new_thread() -> int:
    got = []
    t = threading.Thread(target=lambda: got.append(os.sched_getscheduler(0)))
    t.start()
    t.join()
    return got[0]


def test_fifo_inside_the_block_inherited_by_new_threads_and_restored_after():
    before = os.sched_getscheduler(0)
    with RealTimePriority(5) as rt:
        if rt.error:
            pytest.fail(f"this test needs SCHED_FIFO (CI runs as root): {rt.error}")
        assert rt.policy == "SCHED_FIFO 5"
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 5
        assert _policy_of_new_thread() == os.SCHED_FIFO
    assert os.sched_getscheduler(0) == before
    assert _policy_of_new_thread() == before


def test_opencv_works_in_the_real_time_thread_inside_the_block():
    """No OpenCV worker pool under a real-time loop (its workers, made earlier, would be
    ordinary threads the loop spin-waits for); the old thread count back after."""
    import cv2
    import numpy as np

    cv2.cvtColor(np.zeros((720, 1280, 3), np.uint8), cv2.COLOR_BGR2HSV)   # the pool exists
    before = cv2.getNumThreads()
    with RealTimePriority(5) as rt:
        assert rt.error is None, rt.error
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == before


def test_priority_zero_changes_nothing():
    before = os.sched_getscheduler(0)
    with RealTimePriority(0) as rt:
        assert rt.policy == "SCHED_OTHER" and rt.error is None
        assert os.sched_getscheduler(0) == before


def test_hmi_threads_run_one_priority_below_the_loop_when_asked():
    """``HmiServer.set_realtime``: its asyncio and JPEG threads under SCHED_FIFO (so a
    browser cannot preempt them while they hold the interpreter lock the loop needs);
    threads of other owners untouched."""
    from ground.hmi.server import HmiServer

    with HmiServer("127.0.0.1", 0) as server:
        server.start()
        err = server.set_realtime(4)
        if err:
            pytest.fail(f"this test needs SCHED_FIFO (CI runs as root): {err}")
        for th in (server._thread, server._encoder):
            assert os.sched_getscheduler(th.native_id) == os.SCHED_FIFO
            assert os.sched_getparam(th.native_id).sched_priority == 4
        assert os.sched_getscheduler(0) != os.SCHED_FIFO     # the caller's own: unchanged
