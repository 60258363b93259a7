"""Client of the plant's ``/set_disturbance`` service (rcl_interfaces/srv/SetParameters).

The request carries the disturbance as parameters (docs/CONTRACTS.md): ``joint`` (1..6),
``torque_nm``, ``start_s``, ``duration_s``, ``clear``, and a ``request_id`` of its own, so
the client can resend it safely. Used by ``twin disturb`` and by the launcher for scenarios
with a disturbance.
"""

import math
import time
import uuid

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node

SERVICE = '/set_disturbance'


def _double(name: str, value: float) -> Parameter:
    return Parameter(
        name=name,
        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)),
    )


def disturbance_request(
    joint: int | None = None,
    torque_nm: float | None = None,
    start_s: float | None = None,
    duration_s: float | None = None,
    clear: bool = False,
) -> SetParameters.Request:
    """Build the request; unset fields are left out (the plant applies its defaults). Each
    request gets a new ``request_id``: the plant answers a repeat of it as it answered the
    first (``twin_plant.disturbance.RequestMemo``)."""
    params = [
        Parameter(
            name='request_id',
            value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value=uuid.uuid4().hex
            ),
        )
    ]
    if joint is not None:
        params.append(
            Parameter(
                name='joint',
                value=ParameterValue(
                    type=ParameterType.PARAMETER_INTEGER, integer_value=int(joint)
                ),
            )
        )
    if torque_nm is not None:
        params.append(_double('torque_nm', torque_nm))
    if start_s is not None:
        params.append(_double('start_s', start_s))
    if duration_s is not None and not (math.isinf(duration_s) and duration_s > 0):
        params.append(_double('duration_s', duration_s))
    if clear:
        params.append(
            Parameter(
                name='clear',
                value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True),
            )
        )
    return SetParameters.Request(parameters=params)


def call_disturbance(
    node: Node,
    request: SetParameters.Request,
    timeout_s: float,
    spin_once,
    first_retry_s: float = 0.25,
    max_retry_s: float = 2.0,
) -> tuple[bool, str]:
    """Call the service; ``spin_once(timeout)`` spins the caller's executor.

    A reply can be lost while DDS is still matching the client's response reader, so the
    request is repeated, after ``first_retry_s`` and then at doubling intervals up to
    ``max_retry_s``, until one reply arrives. The repeats carry the request's
    ``request_id``, so the plant applies the request once, when it first arrives.

    Returns ``(accepted, reason)``; raises ``TimeoutError`` when no plant answers within
    ``timeout_s`` and ``ConnectionError`` when the plant leaves before it answered.
    """
    client = node.create_client(SetParameters, SERVICE)
    try:
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise TimeoutError(f'no plant answers on {SERVICE} within {timeout_s:g} s')
            spin_once(0.05)
        wait_s = first_retry_s
        while True:
            future = client.call_async(request)
            retry = min(time.monotonic() + wait_s, deadline)
            while not future.done() and time.monotonic() < retry:
                spin_once(0.05)
            if future.done():
                break
            client.remove_pending_request(future)
            if not client.service_is_ready():
                raise ConnectionError(f'{SERVICE}: the plant left before it answered')
            if time.monotonic() >= deadline:
                raise TimeoutError(f'{SERVICE}: no reply within {timeout_s:g} s')
            wait_s = min(2 * wait_s, max_retry_s)
        results = future.result().results
        if not results:
            return False, 'rejected: empty reply'
        return bool(results[0].successful), results[0].reason
    finally:
        node.destroy_client(client)
