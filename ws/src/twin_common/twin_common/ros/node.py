"""The one ``main`` of every node of the twin (ros2/demos' shape, STYLE rule 3).

:func:`run_node` initialises rclpy, builds the node (bad parameters: one line on stderr,
exit code 2, nothing published), spins it and shuts down cleanly on SIGINT / SIGTERM. What
a node class may provide, read by duck typing:

* ``hot_subscriptions``: the lockstep tick subscriptions, taken by
  :func:`twin_common.ros.spin.spin_hot` without the executor's per-message overhead;
* ``done``: a ``rclpy.task.Future`` whose result (an int) ends the spin and is the exit code;
* ``deadline``: a wall-clock schedule (real time: the plant's periods), served by the same
  loop as the hot subscriptions (:func:`twin_common.ros.spin.spin_hot`);
* ``newest_only``: hot subscriptions whose callback gets only the newest waiting message;
* ``on_shutdown()``: called before the node is destroyed (close a bag, print a summary).

Shutdown first ends rclpy's signal handling (:func:`end_signal_handling`): rclpy hands a
signal to a thread of its own that triggers every executor's SIGINT guard condition without
a lock, and destroying the executor meanwhile freed a guard condition under that thread
(a SIGSEGV in ``rcl_trigger_guard_condition`` at the end of a run on a loaded machine: the
plant left no run record, silently; docs/RELIABILITY.md). Under rclpy's handlers lies this
module's (:func:`start_signal_handling`), so no repeated signal meets the default action
while the node closes.
"""

from collections.abc import Callable, Sequence
import gc
import os
import signal
import sys
import traceback

import rclpy
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import uninstall_signal_handlers
from rclpy.task import Future

from twin_common.realtime import apply_requested
from twin_common.ros.intra import IntraProcess
from twin_common.ros.intra import enabled as intra_enabled
from twin_common.ros.spin import spin_hot

EXIT_OK, EXIT_PARAMS = 0, 2


def fail_line(name: str, exc: BaseException | str) -> str:
    """The one line a node prints for bad start-up input."""
    return f'{name}: error: {" ".join(str(exc).split())}'


_RCLPY_UP = [False]  # rclpy's signal handlers are installed over start_signal_handling's


def _under_rclpy(signum: int, _frame) -> None:
    if _RCLPY_UP[0]:
        return  # rclpy's handler (which calls this one after it) ends the spin
    signal.signal(signum, signal.SIG_DFL)  # before rclpy: end at once, as without a handler
    os.kill(os.getpid(), signum)


def start_signal_handling() -> None:
    """Before ``rclpy.init``: a SIGINT or SIGTERM ends the process as the default action
    would, until rclpy installs its handlers over this one; from then on this one ignores
    them, also after :func:`end_signal_handling` gives it back.

    rclpy restores the handler it found, and with the default action a second SIGTERM
    killed a recorder while it closed its bag (no ``metadata.yaml``). Signals do come again:
    a node's death signal (``PR_SET_PDEATHSIG``) is sent each time the kernel moves it from
    one exiting thread of a killed launcher to the next, so a node gets one SIGTERM per
    launcher thread that was its parent in turn.
    """
    _RCLPY_UP[0] = False
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _under_rclpy)


def end_signal_handling() -> None:
    """Before any guard condition is destroyed: uninstall rclpy's signal handlers (this
    joins rclpy's signal thread, so none of its guard-condition triggers is still running),
    then ignore SIGINT and SIGTERM, so a repeated signal cannot cut short the node's own
    shutdown (the recorder closing its bag, the plant writing its run record); the
    launcher's last resort, SIGKILL, still ends the process."""
    uninstall_signal_handlers()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)


def run_node(
    name: str,
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    run: Callable[[Node, SingleThreadedExecutor], int] | None = None,
) -> None:
    """Run ``make_node()`` until it is done or the process is signalled; exit with its code.

    Parameters
    ----------
    name : str
        The node's name, for the error line.
    make_node : callable
        Builds the node after ``rclpy.init``; a ``ValueError`` (the cores' config errors,
        ``ParamsError``) or an unset required parameter is bad input: exit code 2.
    args : list of str, optional
        Command line (``sys.argv`` by default), ROS arguments included.
    run : callable, optional
        ``run(node, executor) -> exit code`` instead of spinning (a player such as
        ``replay_node`` drives the executor itself).
    """
    run_nodes(name, [make_node], args, run)


def run_nodes(
    name: str,
    makers: Sequence[Callable[[], Node]],
    args: list[str] | None = None,
    run: Callable[[Node, SingleThreadedExecutor], int] | None = None,
) -> None:
    """:func:`run_node` for several nodes in one process: one context, one executor, one
    wait set for all their hot subscriptions (a component container's shape; ``twin launch
    --processes one``). The spin ends when any node's ``done`` completes (its result is the
    exit code) or on SIGINT / SIGTERM; messages between the nodes take the in-process path
    (:mod:`twin_common.ros.intra`); then every node's ``on_shutdown`` runs in the order
    of ``makers``. ``run`` (one node only) as in :func:`run_node`. When the environment asks
    for real-time scheduling (:mod:`twin_common.realtime`), it is applied before
    ``rclpy.init`` (a warning line if not permitted). The hot loop wakes at most every
    ``hot_interval_s`` [s] when every node of the process sets one (a recorder: nothing
    waits on it; :func:`twin_common.ros.spin.spin_hot`'s ``min_interval_s``).
    """
    warning = apply_requested()
    if warning is not None:
        print(f'{name}: warning: {warning}', file=sys.stderr, flush=True)
    start_signal_handling()
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as exc:  # e.g. a params file that rcl cannot parse
        print(fail_line(name, exc), file=sys.stderr, flush=True)
        sys.exit(EXIT_PARAMS)
    _RCLPY_UP[0] = True
    nodes: list[Node] = []
    executor = None
    code = EXIT_OK
    try:
        try:
            for make_node in makers:
                nodes.append(make_node())
        except (ValueError, ParameterUninitializedException) as exc:
            print(fail_line(name, exc), file=sys.stderr, flush=True)
            code = EXIT_PARAMS
            return
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        # Everything built so far lives to the end: out of the collector's sight, so the
        # full collections that the per-message garbage triggers do not walk it each time.
        gc.freeze()
        hot = [sub for node in nodes for sub in (getattr(node, 'hot_subscriptions', ()) or ())]
        newest = [sub for node in nodes for sub in (getattr(node, 'newest_only', ()) or ())]
        deadlines = [d for d in (getattr(node, 'deadline', None) for node in nodes) if d]
        interval = min(getattr(node, 'hot_interval_s', 0.0) for node in nodes)
        if len(deadlines) > 1:
            raise ValueError(f'{name}: {len(deadlines)} nodes with a deadline in one process')
        futures = [f for f in (getattr(node, 'done', None) for node in nodes) if f is not None]
        done = futures[0] if len(futures) == 1 else (_first_of(futures) if futures else None)
        if run is not None:
            code = int(run(nodes[0], executor) or 0)
        elif hot:
            # Several nodes: what they send each other goes through the process, not DDS.
            intra = IntraProcess(nodes, hot) if len(nodes) > 1 and intra_enabled() else None
            if intra is not None:
                nodes[0].get_logger().info(f'in-process path for {", ".join(intra.topics)}')
            spin_hot(
                executor,
                hot,
                done=done,
                deadline=deadlines[0] if deadlines else None,
                newest_only=newest,
                intra=intra,
                min_interval_s=interval,
            )
        elif done is not None:
            executor.spin_until_future_complete(done)
        else:
            executor.spin()
        if run is None and done is not None and done.done():
            code = int(done.result() or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT / SIGTERM: a normal end
    except Exception:
        if rclpy.ok():  # only rclpy's signal handler shuts the context down before `finally`
            traceback.print_exc()  # a bug: show it (the sys.exit below would make it exit 0)
            code = 1
        # else: a signal shut rclpy down while the nodes were being built, a normal end
    finally:
        end_signal_handling()
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            closing = getattr(node, 'on_shutdown', None)
            if closing is not None:
                closing()
            node.destroy_node()
        rclpy.try_shutdown()
        sys.exit(code)


def _first_of(futures: Sequence[Future]) -> Future:
    """A future done with the result of the first of ``futures`` that completes."""
    first = Future()

    def forward(future):
        if not first.done():
            first.set_result(future.result())

    for future in futures:
        future.add_done_callback(forward)
    return first
