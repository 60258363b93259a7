"""Shared fixtures: paths, the shipped parameter set, and a private ROS domain per test."""

import contextlib
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_PARAMS = ROOT / 'ws/src/twin_description/config/paper_as_printed.yaml'
TWIN = ROOT / 'scripts/twin'


def pytest_configure(config):
    """The pytest process's own rclpy participants use the twin's loopback-only DDS
    profile too (Fast DDS reads it once per process, at the first participant)."""
    from twin_common.dds import use_dds_env

    use_dds_env()


@pytest.fixture
def paper_params_path() -> Path:
    return PAPER_PARAMS


@pytest.fixture(scope='session')
def structure():
    from twin_description.structure import StructuralParams

    return StructuralParams.from_files(PAPER_PARAMS)


@contextlib.contextmanager
def hold_ros_domain():
    """Hold a ROS domain id exclusively (its lock file, shared with every pytest process and
    every unpinned ``twin launch`` on this machine: twin_bringup.domains); yields the id."""
    from twin_bringup.domains import DomainError, reserve_domain

    try:
        with reserve_domain() as domain:
            yield domain
    except DomainError as exc:
        pytest.fail(str(exc))


def domain_env(domain: int) -> dict[str, str]:
    """Environment for child processes on ``domain``, DDS on loopback only."""
    from twin_common.dds import dds_env

    return dds_env(os.environ, domain)


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A ROS domain id held exclusively by this test, DDS on loopback only; set in
    ``os.environ`` so in-process rclpy and child processes both use it."""
    with hold_ros_domain() as domain:
        for key, value in domain_env(domain).items():
            if os.environ.get(key) != value:
                monkeypatch.setenv(key, value)
        yield domain


@pytest.fixture
def ros_env(ros_domain) -> dict[str, str]:
    """Environment for child processes of this test (its private domain)."""
    return dict(os.environ)
