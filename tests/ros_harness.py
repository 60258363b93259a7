"""Helpers shared by the node tests: a private rclpy context, a spin loop, and starting and
stopping a node executable with params files."""

from contextlib import contextmanager
from pathlib import Path
import signal
import subprocess
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor


@contextmanager
def harness_node(name: str):
    """A node in its own rclpy context (the test's domain from the environment), with an
    executor; both shut down on exit."""
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor, predicate, timeout_s: float, process=None) -> bool:
    """Spin until ``predicate()`` holds, ``timeout_s`` passes or ``process`` exits."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if process is not None and process.poll() is not None:
            return predicate()
        executor.spin_once(timeout_sec=0.01)
    return predicate()


def start_node(
    executable: Path, param_files: list[Path], env: dict, tmp_path: Path
) -> subprocess.Popen:
    """Start an installed node with ``--params-file`` arguments; stdout and stderr go to
    ``tmp_path/stdout`` and ``tmp_path/stderr``."""
    assert executable.exists(), f'{executable} missing: run scripts/setup'
    args = [str(executable), '--ros-args']
    for path in param_files:
        args += ['--params-file', str(path)]
    return subprocess.Popen(
        args, env=env, stdout=open(tmp_path / 'stdout', 'w'), stderr=open(tmp_path / 'stderr', 'w')
    )


def stop_node(process: subprocess.Popen) -> int:
    """SIGINT (as Ctrl-C), then kill after 10 s; returns the exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
