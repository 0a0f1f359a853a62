"""An rclpy executor spun in a background thread that can be stopped without racing the executor's shutdown.

``Executor.shutdown`` destroys the executor's guard conditions; a thread still inside ``Executor.spin`` then
fails in its wait set (``'NoneType' object has no attribute 'handle'``), and with a ``MultiThreadedExecutor``
callbacks still running in its thread pool fail on destroyed entities (rclpy 7.1's ``shutdown`` does not wait for
them). ``SpinThread`` spins in short ``spin_once`` steps; ``stop`` joins the thread and waits for the callbacks in
flight, so that the executor can then be shut down and its nodes destroyed.
"""
from __future__ import annotations

import threading
import time
from typing import Any

SPIN_STEP_S = 0.05
"""Longest wait of one ``spin_once`` step: how quickly ``stop`` takes effect."""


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
        """Stop spinning; return once the thread has left the executor and its callbacks in flight have finished."""
        deadline = time.monotonic() + timeout_s
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        # A MultiThreadedExecutor's dispatched callbacks (rclpy keeps their tasks in ``_futures``; no public API).
        for task in list(getattr(self._executor, "_futures", ())):
            while not task.done() and time.monotonic() < deadline:
                time.sleep(0.005)
