"""A plain ``colcon build`` (no ``--symlink-install``) into a fresh install space works from any
working directory: configs and scenarios come from the install space (ament index), not from
the source tree, and the installed ``twin`` runs a launch and an experiment."""

import json
import os
from pathlib import Path
import subprocess
import sys

from conftest import ROOT, domain_env, hold_ros_domain
import pytest

pytestmark = pytest.mark.graph  # builds the workspace and starts the node graph


def _clean_env(domain: int) -> dict[str, str]:
    """No trace of the source tree's install space: only the venv's interpreter."""
    venv_bin = str(Path(sys.executable).parent)
    keep = {
        k: v
        for k, v in domain_env(domain).items()
        if k
        in (
            'HOME',
            'ROS_DOMAIN_ID',
            'ROS_AUTOMATIC_DISCOVERY_RANGE',
            'LANG',
            'RMW_IMPLEMENTATION',
            'TMPDIR',
        )
    }
    return {**keep, 'PATH': f'{venv_bin}:/usr/bin:/bin', 'MPLBACKEND': 'Agg'}


@pytest.fixture(scope='module')
def plain_install(tmp_path_factory):
    base = tmp_path_factory.mktemp('plain')
    build = subprocess.run(
        [
            sys.executable,
            '-m',
            'colcon',
            '--log-base',
            str(base / 'log'),
            'build',
            '--base-paths',
            str(ROOT / 'ws/src'),
            '--build-base',
            str(base / 'build'),
            '--install-base',
            str(base / 'install'),
            '--event-handlers',
            'console_cohesion-',
        ],
        cwd=base,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, 'COLCON_HOME': str(base / 'colcon_home')},
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert not (
        base / 'install/twin_bringup/share/twin_bringup/config/scenarios/no_load.yaml'
    ).is_symlink()
    return base


def _run(base: Path, command: str, domain: int) -> subprocess.CompletedProcess:
    elsewhere = base / 'cwd'
    elsewhere.mkdir(exist_ok=True)
    script = f'set -e; source "{base}/install/setup.bash"; {command}'
    return subprocess.run(
        ['bash', '-c', script],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=300,
        env=_clean_env(domain),
    )


def test_plain_install_finds_installed_configs_not_the_source_tree(plain_install):
    with hold_ros_domain() as domain:
        run = _run(
            plain_install,
            'python -c "import json, twin_bringup.scenarios as s, '
            'twin_description.structure as d; print(json.dumps([str(s.param_files()[i]) '
            "for i in range(5)] + [s.__file__, d.package_config('paper_as_printed')"
            '.as_posix()]))"',
            domain,
        )
    assert run.returncode == 0, run.stderr
    paths = json.loads(run.stdout)
    assert all(p.startswith(str(plain_install / 'install')) for p in paths), paths
    assert not any(p.startswith(str(ROOT / 'ws/src')) for p in paths), paths


def test_installed_twin_launches_and_records(plain_install):
    twin = plain_install / 'install/twin_analysis/lib/twin_analysis/twin'
    bag = plain_install / 'bag'
    with hold_ros_domain() as domain:
        run = _run(
            plain_install,
            f'"{twin}" launch --scenario no_load --duration 1 --record "{bag}"',
            domain,
        )
        assert run.returncode == 0, run.stderr[-3000:]
        info = _run(plain_install, f'"{twin}" info "{bag}" --json', domain)
    assert info.returncode == 0, info.stderr
    counts = {name: topic['count'] for name, topic in json.loads(info.stdout)['topics'].items()}
    assert counts['/joint_states'] == 1000 and counts['/effort_command'] == 1000


def test_installed_twin_experiment_finds_its_scenarios(plain_install):
    twin = plain_install / 'install/twin_analysis/lib/twin_analysis/twin'
    out = plain_install / 'experiment'
    with hold_ros_domain() as domain:
        run = _run(
            plain_install,
            f'"{twin}" experiment paper --out "{out}" --duration 0.5 '
            '--scenarios no_load --sets paper_as_printed --controllers regression',
            domain,
        )
    assert run.returncode == 0, run.stderr[-3000:]
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics, 'no metrics written'
