"""An rclpy executor spun in a background thread that can be stopped without racing the executor's shutdown.

``Executor.shutdown`` destroys the executor's guard conditions; a thread still inside ``Executor.spin`` then
fails in its wait set (``'NoneType' object has no attribute 'handle'``), and with a ``MultiThreadedExecutor``
callbacks still running in its thread pool fail on destroyed entities (rclpy 7.1's ``shutdown`` does not wait for
them). ``SpinThread`` spins in short ``spin_once`` steps; ``stop`` joins the thread and waits for the callbacks in
flight, so that the executor can then be shut down and its nodes destroyed; if they outlast its timeout it raises
:class:`SpinStopTimeout` instead of returning, so that nothing is shut down under them.
"""
from __future__ import annotations

import threading
import time
from typing import Any

from .errors import TartanVOError

SPIN_STEP_S = 0.05
"""Longest wait of one ``spin_once`` step: how quickly ``stop`` takes effect."""
CALLBACK_POLL_S = 0.005
"""How often ``stop`` looks whether the callbacks in flight have finished."""


class SpinStopTimeout(TartanVOError):
    """``SpinThread.stop`` timed out: the spin thread or callbacks in flight are still running (the message says
    which); the executor must not be shut down yet."""


class SpinThread:
    """Spins ``executor`` (any rclpy executor) in a daemon thread from ``start()`` until ``stop()``."""

    def __init__(self, executor: Any, name: str = "spin") -> None:
        self._executor = executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        from rclpy.executors import ExternalShutdownException  # here: the module imports without rclpy

        try:
            while not self._stop.is_set() and self._executor.context.ok():
                self._executor.spin_once(timeout_sec=SPIN_STEP_S)
        except ExternalShutdownException:  # the context was shut down during the wait (e.g. rclpy's SIGINT handler)
            pass

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop spinning; return once the thread has left the executor and its callbacks in flight have finished.

        Raises ``SpinStopTimeout`` if that takes longer than ``timeout_s`` seconds (a callback that does not return).
        """
        deadline = time.monotonic() + timeout_s
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            raise SpinStopTimeout(f"spin thread {self._thread.name!r} still inside the executor after {timeout_s} s "
                                  "(a callback running in it has not returned)")
        # A MultiThreadedExecutor's dispatched callbacks (rclpy keeps their tasks in ``_futures``; no public API).
        tasks = list(getattr(self._executor, "_futures", ()))
        while any(not task.done() for task in tasks) and time.monotonic() < deadline:
            time.sleep(CALLBACK_POLL_S)
        running = sum(not task.done() for task in tasks)
        if running:
            raise SpinStopTimeout(f"{running} callback(s) of the executor spun by {self._thread.name!r} still running "
                                  f"after {timeout_s} s")
