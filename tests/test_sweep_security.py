"""Who may run code in a sweep's Dask workers: only the sweep (docs/RELIABILITY.md)."""

from pathlib import Path
import subprocess
import urllib.error
import urllib.request

from conftest import TWIN
from distributed import Client, Security
import pytest
from twin_analysis.sweep.runner import (
    SweepClusterError,
    TlsFiles,
    local_cluster,
    scheduler_security,
)

SPEC = Path(__file__).resolve().parents[1] / (
    'ws/src/twin_analysis/config/sweeps/payload_stiffness.yaml'
)


@pytest.fixture(scope='module')
def cluster():
    with local_cluster(1) as cluster:
        yield cluster


def _submit(address: str, security) -> int:
    with Client(address, security=security, timeout='3s') as client:
        return client.submit(lambda x: x + 1, 41).result(timeout=30)


def test_the_sweeps_own_client_submits_work(cluster):
    assert cluster.scheduler_address.startswith('tls://127.0.0.1:')
    assert _submit(cluster.scheduler_address, cluster.security) == 42


def _identity_without_client_certificate(address: str) -> dict:
    """A scheduler RPC over TLS that trusts any server and shows no certificate."""
    import asyncio
    import ssl

    from distributed.comm import connect

    context = ssl.create_default_context()
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE

    async def call():
        comm = await connect(address, timeout='3s', ssl_context=context)
        await comm.write({'op': 'identity', 'reply': True})
        return await comm.read()

    return asyncio.run(call())


def test_a_client_without_the_sweeps_credentials_cannot_submit(cluster):
    with pytest.raises((OSError, TimeoutError)):
        _submit(cluster.scheduler_address, Security.temporary())  # another key pair
    with pytest.raises((OSError, TimeoutError)):
        _identity_without_client_certificate(cluster.scheduler_address)
    with pytest.raises((OSError, TimeoutError)):
        _submit(cluster.scheduler_address.replace('tls://', 'tcp://'), None)  # plain TCP


def test_no_dashboard_and_no_http_api(cluster):
    ports = {s.getsockname()[1] for s in cluster.scheduler.http_server._sockets.values()}
    assert ports
    for port in ports:
        for path in (
            '/status',
            '/info/main/workers.html',
            '/json/identity.json',
            '/health',
            '/metrics',
        ):
            with pytest.raises(urllib.error.HTTPError) as error:
                urllib.request.urlopen(f'http://127.0.0.1:{port}{path}', timeout=10)
            assert error.value.code == 404, path


def test_a_remote_scheduler_needs_tls_credentials(tmp_path):
    with pytest.raises(SweepClusterError, match='expected a tls:// address'):
        scheduler_security('tcp://127.0.0.1:8786')
    with pytest.raises(SweepClusterError, match='needs TLS credentials'):
        scheduler_security('tls://127.0.0.1:8786')
    with pytest.raises(SweepClusterError, match='--tls-cert .*no such file'):
        scheduler_security('tls://127.0.0.1:8786', TlsFiles(SPEC, tmp_path / 'missing.pem'))
    run = subprocess.run(
        [
            str(TWIN),
            'sweep',
            str(SPEC),
            '--out',
            str(tmp_path / 'out'),
            '--scheduler',
            'tcp://127.0.0.1:8786',
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if not ln.startswith('[setup]')]
    assert len(lines) == 1 and 'tls://' in lines[0], run.stderr
    assert not (tmp_path / 'out').exists()
