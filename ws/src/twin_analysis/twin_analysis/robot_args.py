"""``--robot URDF|NAME --joints JOINTS.yaml``: the arm of a ``twin`` command (launch,
experiment, view, bench, foxglove); without ``--robot`` the paper's arm of ``--params``."""

from twin_description.arm import ElasticArm, RobotFiles, robot_files


def add_robot_arguments(parser) -> None:
    parser.add_argument(
        '--robot',
        default=None,
        metavar='URDF|NAME',
        help='any serial arm: a URDF (with --joints) or a shipped arm '
        '(panda); default: the paper arm of --params',
    )
    parser.add_argument(
        '--joints',
        default=None,
        metavar='JOINTS.yaml',
        help="the arm's joints file: per joint K, D, J, friction, limits (twin_description.arm)",
    )


def robot_from_args(args) -> tuple[RobotFiles, ElasticArm] | None:
    """The files and the validated arm of ``--robot``/``--joints``, or None (paper arm)."""
    if args.robot is None:
        if args.joints is not None:
            raise ValueError('--joints: needs --robot URDF')
        return None
    files = robot_files(args.robot, args.joints)
    return files, ElasticArm.from_files(files.urdf, files.joints)
