"""SpinThread: an executor spun in the background stops before the executor shuts down (no wait-set race)."""
from __future__ import annotations

import contextlib
import os
import threading
import time
from typing import Any, Iterator

import pytest

from tartanvo_ros.spinning import SPIN_STEP_S, SpinThread

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
rclpy = pytest.importorskip("rclpy")


@contextlib.contextmanager
def _context_and_thread_errors() -> Iterator["tuple[Any, list]"]:
    """A fresh rclpy context (localhost, its own domain) and the exceptions any thread raised meanwhile."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=97)
    errors: list = []
    previous_hook = threading.excepthook
    threading.excepthook = lambda args: errors.append(args.exc_value)
    try:
        yield ctx, errors
    finally:
        threading.excepthook = previous_hook
        ctx.try_shutdown()


def test_stop_leaves_the_executor_before_shutdown_and_callbacks_ran():
    from rclpy.executors import SingleThreadedExecutor

    with _context_and_thread_errors() as (ctx, errors):
        node = rclpy.create_node("spin_test", context=ctx)
        ticks: list = []
        node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        spinner = SpinThread(executor)
        spinner.start()
        deadline = time.monotonic() + 5.0
        while len(ticks) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        start = time.monotonic()
        spinner.stop()
        stopped_after = time.monotonic() - start
        assert not spinner._thread.is_alive() and stopped_after < 10 * SPIN_STEP_S
        count = len(ticks)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        time.sleep(0.05)
        assert len(ticks) >= 3 and len(ticks) == count  # callbacks ran while spinning, none after stop
    assert errors == []


def test_context_shut_down_during_the_wait_ends_spinning_quietly(monkeypatch):
    """rclpy's SIGINT handler shuts the context down while ``spin_once`` waits: the thread ends, no exception."""
    import tartanvo_ros.spinning as spinning
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setattr(spinning, "SPIN_STEP_S", 2.0)  # the thread is inside the wait when the context goes down
    with _context_and_thread_errors() as (ctx, errors):
        node = rclpy.create_node("spin_shutdown_test", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        spinner = SpinThread(executor)
        spinner.start()
        time.sleep(0.3)
        ctx.shutdown()
        spinner._thread.join(timeout=5.0)
        assert not spinner._thread.is_alive()
        spinner.stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert errors == []


@pytest.mark.parametrize("executor_kind", ["single", "multi"])
def test_stop_raises_when_a_callback_outlasts_the_timeout(executor_kind):
    """A callback still running when ``stop`` times out (in the spin thread itself, or in a MultiThreadedExecutor's
    pool): ``stop`` raises naming it instead of returning as if the executor could be shut down."""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    from tartanvo_ros.spinning import SpinStopTimeout

    callback_s, timeout_s = 1.0, 0.2
    with _context_and_thread_errors() as (ctx, errors):
        node = rclpy.create_node("spin_timeout_test", context=ctx)
        entered, done = threading.Event(), threading.Event()

        def slow() -> None:
            timer.cancel()
            entered.set()
            time.sleep(callback_s)
            done.set()

        timer = node.create_timer(0.01, slow)
        multi = executor_kind == "multi"
        executor = MultiThreadedExecutor(2, context=ctx) if multi else SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        spinner = SpinThread(executor)
        spinner.start()
        assert entered.wait(5.0)
        start = time.monotonic()
        match = r"1 callback\(s\) .* still running" if multi else "still inside the executor"
        with pytest.raises(SpinStopTimeout, match=match):
            spinner.stop(timeout_s=timeout_s)
        assert time.monotonic() - start < callback_s and not done.is_set()
        assert done.wait(5.0)
        spinner.stop()  # the callback has returned: now it stops
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert errors == []
