"""Launch the arm emulator and the controller, and optionally the MCAP recorder.

    ros2 launch uosc_ros uosc.launch.py mode:=dynamics_qp
    ros2 launch uosc_ros uosc.launch.py clock_mode:=lockstep record:=true output:=/tmp/run.mcap
    ros2 launch uosc_ros uosc.launch.py controller_params:=/path/my_controller.yaml

Arguments: ``mode`` (gravity | osc | qp | dynamics_qp), ``clock_mode`` (realtime |
lockstep: one physics step per command), ``controller_params`` / ``emulator_params``
(parameter files; default the packaged ``config/*.yaml``), ``record`` (true | false),
``output`` (the recorder's MCAP file; empty: ``uosc_<date>_<time>.mcap`` in the working
directory). ``mode`` and ``clock_mode`` override the files.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'uosc_ros'
MODES = ['gravity', 'osc', 'qp', 'dynamics_qp']  # uosc_ros.config.MODES
CLOCK_MODES = ['realtime', 'lockstep']  # uosc_ros.nodes.emulator_params.CLOCK_MODES


def text(name: str) -> ParameterValue:
    """The launch argument ``name`` as a string parameter (never YAML-typed: '' stays '')."""
    return ParameterValue(LaunchConfiguration(name), value_type=str)


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare(PACKAGE)
    arguments = [
        DeclareLaunchArgument(
            'mode', default_value='dynamics_qp', choices=MODES, description='controller mode'
        ),
        DeclareLaunchArgument(
            'clock_mode',
            default_value='realtime',
            choices=CLOCK_MODES,
            description='emulator clock: 1 kHz wall clock, or one step per command',
        ),
        DeclareLaunchArgument(
            'controller_params',
            default_value=PathJoinSubstitution([share, 'config', 'controller.yaml']),
            description='parameter file of the controller',
        ),
        DeclareLaunchArgument(
            'emulator_params',
            default_value=PathJoinSubstitution([share, 'config', 'emulator.yaml']),
            description='parameter file of the emulator',
        ),
        DeclareLaunchArgument(
            'record',
            default_value='false',
            choices=['true', 'false'],
            description='also run the MCAP recorder',
        ),
        DeclareLaunchArgument(
            'output',
            default_value='',
            description='MCAP file of the recorder; empty: uosc_<date>_<time>.mcap here',
        ),
    ]
    emulator = Node(
        package=PACKAGE,
        executable='emulator',
        name='arm_emulator',
        output='screen',
        parameters=[
            LaunchConfiguration('emulator_params'),
            {'clock_mode': text('clock_mode')},
        ],
    )
    controller = Node(
        package=PACKAGE,
        executable='controller',
        name='uosc_controller',
        output='screen',
        parameters=[LaunchConfiguration('controller_params'), {'mode': text('mode')}],
    )
    recorder = Node(
        package=PACKAGE,
        executable='recorder',
        name='uosc_recorder',
        output='screen',
        parameters=[{'output': text('output')}],
        condition=IfCondition(LaunchConfiguration('record')),
    )
    return LaunchDescription([*arguments, emulator, controller, recorder])
