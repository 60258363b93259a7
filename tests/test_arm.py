"""Any serial arm: a URDF plus a validated joints file (twin_description.arm); the shipped
7-joint Panda; bad files name the joint."""

import shutil

from conftest import ROOT
import numpy as np
import pytest
from twin_description.arm import ArmError, ElasticArm
import yaml

PANDA = ROOT / 'ws/src/twin_description/robots/panda'


@pytest.fixture
def panda() -> ElasticArm:
    return ElasticArm.from_files(PANDA / 'panda.urdf', PANDA / 'panda_joints.yaml')


def test_panda_has_seven_elastic_joints_and_the_fingers_locked(panda):
    assert panda.joint_names == tuple(f'panda_joint{i}' for i in range(1, 8))
    model = panda.build_model()
    assert model.nq == model.nv == 7 and list(model.names[1:]) == list(panda.joint_names)
    np.testing.assert_array_equal(panda.stiffness_nm_per_rad, 7000.0)
    np.testing.assert_array_equal(panda.rotor_inertia_kgm2, [0.1] * 4 + [0.02] * 3)
    # limits from the URDF's <limit> (Franka's datasheet values)
    np.testing.assert_array_equal(panda.effort_limit_nm, [87.0] * 4 + [12.0] * 3)
    assert panda.position_lower_rad[3] == -3.0718 and panda.position_upper_rad[5] == 3.7525
    assert 'panda_finger_joint1" type="fixed"' in panda.urdf
    assert 'K, D and viscous friction from the <dynamics> tags' in panda.source


def test_paper_arm_is_one_such_arm(structure):
    arm = ElasticArm.from_structure(structure)
    assert arm.joint_names == structure.joint_names
    np.testing.assert_array_equal(arm.stiffness_nm_per_rad, structure.stiffness_nm_per_rad)
    assert arm.build_model().nv == 6


def _write(tmp_path, spec: dict, urdf: str | None = None):
    urdf_path = tmp_path / 'arm.urdf'
    if urdf is None:
        shutil.copy(PANDA / 'panda.urdf', urdf_path)
    else:
        urdf_path.write_text(urdf)
    joints = tmp_path / 'joints.yaml'
    joints.write_text(yaml.safe_dump(spec, sort_keys=False))
    return urdf_path, joints


def _spec() -> dict:
    return yaml.safe_load((PANDA / 'panda_joints.yaml').read_text())


@pytest.mark.parametrize(
    'change, match',
    [
        (
            lambda s: s['joints'].pop('panda_joint4'),
            "joint 'panda_joint4' of the URDF .* is neither under 'joints' nor under 'locked'",
        ),
        (
            lambda s: s['joints'].update(panda_joint9=dict(s['joints']['panda_joint1'])),
            "joint 'panda_joint9': not in the URDF",
        ),
        (
            lambda s: s.update(locked=['panda_finger_joint1']),
            "joint 'panda_finger_joint2' of the URDF",
        ),
        (
            lambda s: s['joints']['panda_joint3'].update(stiffness_nm_per_rad=-1.0),
            "joint 'panda_joint3': key 'stiffness_nm_per_rad': expected a finite value > 0",
        ),
        (
            lambda s: s['joints']['panda_joint2'].pop('rotor_inertia_kgm2'),
            "joint 'panda_joint2': key 'rotor_inertia_kgm2': missing",
        ),
        (
            lambda s: s['joints']['panda_joint5'].update(stifness_nm_per_rad=1.0),
            "joint 'panda_joint5': key 'stifness_nm_per_rad': unknown",
        ),
        (
            lambda s: s['joints']['panda_joint6'].update(position_limits_rad=[1.0, -1.0]),
            "joint 'panda_joint6': key 'position_limits_rad': expected",
        ),
        (
            lambda s: s.update(joints=dict(reversed(list(s['joints'].items())))),
            "joint 'panda_joint7': out of chain order",
        ),
        (lambda s: s.pop('source'), "key 'source': expected a non-empty string"),
    ],
)
def test_bad_joints_file_names_the_joint(tmp_path, change, match):
    spec = _spec()
    change(spec)
    urdf, joints = _write(tmp_path, spec)
    with pytest.raises(ArmError, match=match):
        ElasticArm.from_files(urdf, joints)


def test_bad_urdf_is_one_error(tmp_path):
    urdf, joints = _write(
        tmp_path, _spec(), '<robot name="x"><joint name="j" type="revolute"></joint></robot>'
    )
    with pytest.raises(ArmError, match='joint j: expected <parent link> and <child link>'):
        ElasticArm.from_files(urdf, joints)
    with pytest.raises(ArmError, match='cannot read the URDF'):
        ElasticArm.from_files(tmp_path / 'missing.urdf', joints)
