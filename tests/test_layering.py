"""The house plan's layering (docs/ARCHITECTURE.md), checked on the source tree.

* STYLE rule 1: every core module imports without rclpy or any ``*_msgs`` (ROS-side modules
  are ``*_node.py``, ``ros_params.py`` and the ``twin_common.ros`` package);
* each package imports only the packages below it (``ALLOWED``), which is a DAG, and lists
  them in its ``package.xml``;
* nothing imports ``fe_params`` except what uses FE results.
"""

import ast
from graphlib import CycleError, TopologicalSorter
import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT
import pytest

SRC = ROOT / 'ws/src'
# package -> the project packages it may import (docs/ARCHITECTURE.md).
ALLOWED = {
    'twin_common': set(),
    'twin_description': {'twin_common'},
    'fe_params': {'twin_common', 'twin_description'},
    'trajectory': {'twin_common', 'twin_description'},
    'twin_plant': {'twin_common', 'twin_description'},
    'twin_controller': {'twin_common', 'twin_description', 'trajectory'},
    'twin_bringup': {
        'twin_common',
        'twin_description',
        'trajectory',
        'twin_plant',
        'twin_controller',
    },
    'twin_analysis': {
        'twin_common',
        'twin_description',
        'fe_params',
        'trajectory',
        'twin_plant',
        'twin_controller',
        'twin_bringup',
    },
    'twin_examples': {'twin_common', 'twin_description'},
}
CORE_PACKAGES = (
    'twin_common',
    'twin_description',
    'fe_params',
    'trajectory',
    'twin_plant',
    'twin_controller',
)
# Packages that use FE results and so may import fe_params.
FE_USERS = {'twin_analysis'}


def _packages() -> list[str]:
    return sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').exists())


def _modules(package: str) -> dict[str, Path]:
    modules = {}
    for path in sorted((SRC / package / package).rglob('*.py')):
        rel = path.relative_to(SRC / package).with_suffix('')
        modules['.'.join(rel.parts).removesuffix('.__init__')] = path
    return modules


def _is_ros_side(module: str) -> bool:
    last = module.rsplit('.', 1)[-1]
    return (
        last.endswith('_node') or last.startswith('ros_') or module.startswith('twin_common.ros')
    )


def _imported_packages(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name.split('.')[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split('.')[0])
    return found


def test_every_package_is_in_the_plan():
    assert set(_packages()) <= set(ALLOWED), set(_packages()) - set(ALLOWED)
    assert set(CORE_PACKAGES) <= set(_packages())


def test_the_allowed_imports_form_no_cycle():
    try:
        order = list(TopologicalSorter(ALLOWED).static_order())
    except CycleError as exc:  # pragma: no cover - a failure message
        pytest.fail(f'cycle in ALLOWED: {exc.args[1]}')
    assert order[0] == 'twin_common'


@pytest.mark.parametrize('package', _packages())
def test_package_imports_only_the_packages_below_it(package):
    ours = set(ALLOWED)
    for module, path in _modules(package).items():
        used = (_imported_packages(path) & ours) - {package}
        assert used <= ALLOWED[package], f'{module} imports {sorted(used - ALLOWED[package])}'
        if package not in FE_USERS:
            assert 'fe_params' not in used or package == 'fe_params', module


@pytest.mark.parametrize('package', _packages())
def test_package_xml_lists_what_the_package_imports(package):
    root = ET.parse(SRC / package / 'package.xml').getroot()
    depends = {e.text for e in root if e.tag in ('depend', 'exec_depend')}
    used = set()
    for path in _modules(package).values():
        used |= _imported_packages(path)
    ros_like = {
        name
        for name in used
        if name in ALLOWED
        or name.endswith(('_msgs', '_srvs'))
        or name in ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'ament_index_python')
    }
    ros_like.discard(package)
    assert ros_like <= depends, f'{package}/package.xml misses {sorted(ros_like - depends)}'


def test_cores_import_without_rclpy(tmp_path):
    blocker = tmp_path / 'block'
    blocker.mkdir()
    for name in (
        'rclpy',
        'sensor_msgs',
        'std_msgs',
        'trajectory_msgs',
        'rosgraph_msgs',
        'std_srvs',
        'rcl_interfaces',
        'builtin_interfaces',
    ):
        (blocker / f'{name}.py').write_text(f"raise ImportError('{name} blocked')\n")
    modules = [m for package in CORE_PACKAGES for m in _modules(package) if not _is_ros_side(m)]
    assert len(modules) >= 20
    code = 'import importlib, sys\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\n'
    env = {
        **os.environ,
        'PYTHONPATH': f'{blocker}:{Path(sys.path[0])}:' + os.environ.get('PYTHONPATH', ''),
    }
    run = subprocess.run(
        [sys.executable, '-c', code, *modules], capture_output=True, text=True, env=env
    )
    assert run.returncode == 0, run.stderr
