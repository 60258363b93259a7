"""MuJoCo equivalent of the flexible-joint arm (MJCF), the yardstick of ``twin bench``.

:func:`mjcf_from_plant` writes the same two-mass elastic-joint model as the plant (link
bodies, rotors with armature, springs as fixed tendons); MuJoCo's compiler is not needed to
build it. Pure: no rclpy.
"""

import numpy as np

_AXES = {'X': '1 0 0', 'Y': '0 1 0', 'Z': '0 0 1'}


def _axis(joint) -> str:
    name = joint.shortname()
    if name.startswith('JointModelR') and name[-1] in _AXES and len(name) == 12:
        return _AXES[name[-1]]
    axis = getattr(joint, 'axis', None)
    if axis is None:
        raise ValueError(f'mjcf: expected revolute joints, found {name}')
    return ' '.join(f'{a:.17g}' for a in np.asarray(axis).ravel())


def _vec(values) -> str:
    return ' '.join(f'{float(v):.17g}' for v in np.asarray(values).ravel())


def mjcf_from_plant(plant) -> str:
    """MJCF of the two-mass elastic-joint arm of a :class:`~twin_plant.plant.FlexibleJointPlant`.

    What it models, per joint ``i`` (Pinocchio's link model of the plant, payload included):

    * link body ``link_i`` on hinge ``q_i``: Pinocchio's joint placement (position and
      rotation in the parent's frame), its axis, the body's mass, COM and inertia about the
      COM (URDF fixed links already merged by Pinocchio), as principal axes and moments.
      The paper's Table 4 moments violate the triangle inequality ``A + B >= C`` of a
      physical body (e.g. link 1: 1.374e-4 > 9.108e-5 + 3.826e-5 kg m^2), which MuJoCo's
      compiler rejects; so the MJCF carries a placeholder and :func:`set_link_inertias`
      writes the true moments into the compiled model's ``body_inertia`` (the dynamics use
      them as given, as Pinocchio does);
    * rotor body ``rotor_i`` on hinge ``theta_i`` about the same axis, attached to the
      *parent* link at the joint frame, with ``armature = J_i`` and a negligible mass of
      1e-9 kg (the Spong model: the rotor is a pure inertia about its axis, no gyroscopic
      coupling, no mass carried by the links);
    * fixed tendon ``spring_i = theta_i - q_i`` with ``stiffness = K_i``,
      ``damping = D_i``, rest length 0: the tendon force ``-K (theta - q) - D (thd - qd)``
      acts on ``theta_i`` and its opposite on ``q_i``, i.e. the elastic joint;
    * motor actuator on ``theta_i`` (gear 1, no limits): ``tau_m``;
    * gravity ``(0, 0, -9.81)``, no contacts, RK4 at the plant's sub-step ``h``.

    Friction and brake damping of the plant are not modelled (the benchmark runs without).
    """
    model, s = plant.model, plant.config.structure
    K, D, J = s.stiffness_nm_per_rad, s.damping_nms_per_rad, s.rotor_inertia_kgm2
    g = np.asarray(model.gravity.linear)
    lines = [
        '<mujoco model="twin_flexible_arm">',
        f'  <option timestep="{plant.config.substep_s:.17g}" integrator="RK4" '
        f'gravity="{_vec(g)}">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    depth = {0: 1}
    closers = []
    for i in range(1, model.njoints):
        parent = model.parents[i]
        if parent != i - 1:
            raise ValueError('mjcf: expected a serial chain')
        pad = '  ' * (depth[parent] + 1)
        placement = model.jointPlacements[i]
        quat = pin_quat(placement.rotation)
        inertia = model.inertias[i]
        axis = _axis(model.joints[i])
        pos, q = _vec(placement.translation), _vec(quat)
        lines.append(f'{pad}<body name="rotor_{i}" pos="{pos}" quat="{q}">')
        lines.append(
            f'{pad}  <joint name="theta_{i}" type="hinge" axis="{axis}" '
            f'armature="{J[i - 1]:.17g}"/>'
        )
        lines.append(f'{pad}  <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>')
        lines.append(f'{pad}</body>')
        lines.append(f'{pad}<body name="link_{i}" pos="{pos}" quat="{q}">')
        lines.append(f'{pad}  <joint name="q_{i}" type="hinge" axis="{axis}"/>')
        principal, axes = _principal(inertia.inertia)
        # A placeholder that MuJoCo's compiler accepts; set_link_inertias writes the true
        # principal moments into the compiled model (see the docstring).
        lines.append(
            f'{pad}  <inertial pos="{_vec(inertia.lever)}" mass="{inertia.mass:.17g}" '
            f'quat="{_vec(pin_quat(axes))}" diaginertia="{_vec([principal.mean()] * 3)}"'
            '/>'
        )
        closers.append(f'{pad}</body>')
        depth[i] = depth[parent] + 1
    lines += reversed(closers)
    lines.append('  </worldbody>')
    lines.append('  <tendon>')
    for i in range(1, model.njoints):
        lines.append(
            f'    <fixed name="spring_{i}" stiffness="{K[i - 1]:.17g}" '
            f'damping="{D[i - 1]:.17g}" springlength="0">'
        )
        lines.append(f'      <joint joint="theta_{i}" coef="1"/>')
        lines.append(f'      <joint joint="q_{i}" coef="-1"/>')
        lines.append('    </fixed>')
    lines.append('  </tendon>')
    lines.append('  <actuator>')
    for i in range(1, model.njoints):
        lines.append(f'    <motor name="motor_{i}" joint="theta_{i}" gear="1"/>')
    lines.append('  </actuator>')
    lines.append('</mujoco>')
    return '\n'.join(lines) + '\n'


def _principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and a right-handed rotation whose columns are the axes."""
    moments, axes = np.linalg.eigh(np.asarray(inertia, dtype=float))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return moments, axes


def link_principal_inertias(plant) -> list[np.ndarray]:
    """Principal moments of the link bodies ``link_1..6`` of :func:`mjcf_from_plant`."""
    return [_principal(plant.model.inertias[i].inertia)[0] for i in range(1, plant.model.njoints)]


def set_link_inertias(mj_model, plant) -> None:
    """Write the plant's principal link inertias into a compiled :func:`mjcf_from_plant`."""
    for i, moments in enumerate(link_principal_inertias(plant), start=1):
        mj_model.body_inertia[mj_model.body(f'link_{i}').id] = moments


def pin_quat(rotation) -> np.ndarray:
    """Rotation matrix -> MuJoCo quaternion ``(w, x, y, z)``."""
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(rotation))
    return np.array([q.w, q.x, q.y, q.z])
