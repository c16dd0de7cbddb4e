"""Run several nodes in one process: a private rclpy context, executors spinning in threads.

Used by the demo (simulated rig + verifier + a scoring client in one process) and by the tests.
Closing always shuts every executor down and joins its thread before the context goes (an rclpy
process that exits with executors still spinning aborts).
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import (Executor, ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node


def wait_until(predicate: Callable[[], Any], timeout: float, interval: float = 0.01) -> Any:
    """Poll ``predicate`` until it is truthy (returned) or ``timeout`` s pass (returns the last value)."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(interval)


class LiveHarness:
    """A private rclpy context with executors spinning in daemon threads.

    ``errors`` collects the tracebacks of callbacks that raised inside a spin thread, so a caller
    can tell a dead node from a quiet one. Use as a context manager.
    """

    def __init__(self, args: list[str] | None = None) -> None:
        self.context = Context()
        rclpy.init(args=args, context=self.context)
        self.executors: list[Executor] = []
        self.threads: list[threading.Thread] = []
        self.nodes: list[Node] = []
        self.errors: list[str] = []

    def spin(self, *nodes: Node, threads: int = 1) -> Executor:
        """Spin ``nodes`` in a new executor (single-threaded, or a pool of ``threads``) in a thread."""
        ex: Executor = (SingleThreadedExecutor(context=self.context) if threads == 1
                        else MultiThreadedExecutor(num_threads=threads, context=self.context))
        for n in nodes:
            ex.add_node(n)
            if n not in self.nodes:
                self.nodes.append(n)

        def run() -> None:
            try:
                ex.spin()
            except ExternalShutdownException:
                pass
            except Exception:  # a callback raised: the caller must see it
                self.errors.append(traceback.format_exc())

        th = threading.Thread(target=run, name=f"spin-{len(self.threads)}", daemon=True)
        th.start()
        self.executors.append(ex)
        self.threads.append(th)
        return ex

    def own(self, node: Node) -> Node:
        """Destroy ``node`` at :meth:`close` (a node not spun by this harness)."""
        self.nodes.append(node)
        return node

    def close(self) -> None:
        """Shut every executor down, join the spin threads, destroy the nodes, end the context.

        Raises:
            RuntimeError: a spin thread did not end.
        """
        for ex in self.executors:
            ex.shutdown(timeout_sec=5.0)
        for th in self.threads:
            th.join(timeout=10.0)
        for n in self.nodes:
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001 - a node half torn down by its executor
                pass
        rclpy.try_shutdown(context=self.context)
        alive = [th.name for th in self.threads if th.is_alive()]
        if alive:
            raise RuntimeError(f"spin threads still running: {alive}")

    def __enter__(self) -> LiveHarness:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
