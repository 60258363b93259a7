"""Issue 17 item 8: bad input gives one line naming the argument, file or key, and exit 2.

Each case is the ``twin`` command a user types; none starts a node (every check runs before
anything does), so these take a second or two each.
"""

from pathlib import Path
import subprocess

from conftest import PAPER_PARAMS, TWIN
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _hex_beam() -> bytes:
    from ansys.mapdl.reader import examples

    return Path(examples.hexarchivefile).read_bytes()


def _corrupted_bag(tmp: Path) -> Path:
    from test_bags import _write_bag

    bag = tmp / 'corrupted'
    _write_bag(bag)
    data = bytearray((bag / 'corrupted.mcap').read_bytes())
    data[len(data) // 3] ^= 0x10
    (bag / 'corrupted.mcap').write_bytes(bytes(data))
    return bag


def _params_with(tmp: Path, old: str, new: str) -> Path:
    text = PAPER_PARAMS.read_text()
    assert old in text
    path = tmp / 'params.yaml'
    path.write_text(text.replace(old, new, 1))
    return path


def _extra(tmp: Path, text: str) -> Path:
    path = tmp / 'extra.yaml'
    path.write_text(text)
    return path


def _file(tmp: Path) -> Path:
    path = tmp / 'a_file'
    path.write_text('not a directory\n')
    return path


CASES = {
    'out dir under a file': (
        lambda t: ['analyze', str(t / 'bag'), '--out', str(_file(t) / 'out')],
        'a_file is a file',
    ),
    'out dir unwritable': (
        lambda t: ['analyze', str(t / 'bag'), '--out', '/proc/sys/twin'],
        '--out /proc/sys/twin: cannot write there',
    ),
    'record under a file': (lambda t: ['launch', '--record', str(_file(t) / 'bag')], '--record'),
    'node settings given as a structural set': (
        lambda t: [
            'launch',
            '--params',
            str(_extra(t, 'plant_node:\n  ros__parameters:\n    plant.integrator: rk4\n')),
        ],
        'not a structural parameter set',
    ),
    'record over an existing path': (
        lambda t: ['launch', '--record', str(_file(t))],
        'a_file: exists already, not overwriting',
    ),
    'experiment out under a file': (
        lambda t: ['experiment', 'paper', '--out', str(_file(t) / 'x')],
        '--out',
    ),
    'empty cdb': (
        lambda t: [
            'fe',
            'modal',
            str(_write(t / 'e.cdb', b'')),
            '--free',
            '--json',
            str(t / 'm.json'),
        ],
        'e.cdb: no elements',
    ),
    'garbage cdb': (
        lambda t: [
            'fe',
            'modal',
            str(_write(t / 'g.cdb', bytes(range(256)) * 4)),
            '--free',
            '--json',
            str(t / 'm.json'),
        ],
        'g.cdb',
    ),
    'truncated cdb': (
        lambda t: [
            'fe',
            'modal',
            str(_write(t / 't.cdb', _hex_beam()[:40000])),
            '--free',
            '--json',
            str(t / 'm.json'),
        ],
        'truncated',
    ),
    'analyze a corrupted bag': (
        lambda t: ['analyze', str(_corrupted_bag(t)), '--out', str(t / 'out')],
        'corrupted',
    ),
    'disturb timeout nan': (
        lambda t: ['disturb', '--joint', '2', '--torque', '1', '--timeout', 'nan'],
        '--timeout',
    ),
    'control period 0': (
        lambda t: [
            'launch',
            '--param-file',
            str(
                _extra(
                    t, 'plant_node:\n  ros__parameters:\n    plant:\n      control_period_s: 0.0\n'
                )
            ),
        ],
        'plant.control_period_s',
    ),
    'bad structural value': (
        lambda t: [
            'launch',
            '--params',
            str(_params_with(t, 'mass_kg: [0.117', 'mass_kg: [-0.117')),
        ],
        'link.mass_kg',
    ),
    'scenario joint 2.7': (
        lambda t: [
            'launch',
            '--param-file',
            str(_extra(t, _SCENARIO.format(joint='2.7', torque='1.0'))),
        ],
        'launch.disturbance.joint: expected an integer',
    ),
    'scenario joint true': (
        lambda t: [
            'launch',
            '--param-file',
            str(_extra(t, _SCENARIO.format(joint='true', torque='1.0'))),
        ],
        'launch.disturbance.joint: expected an integer',
    ),
    'list-valued torque': (
        lambda t: [
            'launch',
            '--param-file',
            str(_extra(t, _SCENARIO.format(joint='2', torque='[1.0, 2.0]'))),
        ],
        'launch.disturbance.torque_nm: expected a number',
    ),
    '1e6 N m disturbance': (
        lambda t: [
            'launch',
            '--param-file',
            str(_extra(t, _SCENARIO.format(joint='2', torque='1.0e+6'))),
        ],
        'plant.max_disturbance_nm',
    ),
    'sweep linspace of 1e8 points': (
        lambda t: ['sweep', str(_extra(t, _SWEEP)), '--out', str(t / 'out'), '--dry-run'],
        'expected at most 10000 points',
    ),
}
_SCENARIO = (
    'twin_launch:\n  ros__parameters:\n    launch.disturbance.joint: {joint}\n'
    '    launch.disturbance.torque_nm: {torque}\n'
)
_SWEEP = """name: huge
base: {scenario: no_load}
duration_s: 0.05
parameters:
  plant.payload.mass_kg: {linspace: [0.0, 1.0, 100000000]}
metrics:
  columns:
    steady_pp_rad: [max]
"""


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize('case', sorted(CASES))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path):
    make_args, needle = CASES[case]
    run = subprocess.run(
        [str(TWIN), *make_args(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    lines = [ln for ln in run.stderr.splitlines() if not ln.startswith('[setup]')]
    assert run.returncode == 2, run.stderr[-2000:]
    assert len(lines) == 1 and needle in lines[0], run.stderr[-2000:]
    assert 'Traceback' not in run.stderr


@pytest.mark.graph
def test_view_prints_the_url_it_serves_when_its_port_is_taken():
    import re
    import socket
    import urllib.request

    from conftest import domain_env, hold_ros_domain

    with socket.socket() as taken, hold_ros_domain() as domain:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        view = subprocess.Popen(
            [str(TWIN), 'view', '--port', str(port)],
            env=domain_env(domain),
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            line = next(ln for ln in view.stderr if 'serving' in ln)
            served = int(re.search(r'http://127\.0\.0\.1:(\d+)/', line).group(1))
            assert served != port and f'port {port} was taken' in line
            with urllib.request.urlopen(f'http://127.0.0.1:{served}/', timeout=30) as page:
                assert page.status == 200
        finally:
            view.terminate()
            view.wait(30)
