"""`ros2 launch ptt_ros register_node.launch.py [params_file:=FILE] [mode:=pair] [input_topic:=/velodyne_points]
[source_topic:=...] [target_topic:=...]`: register_node with a parameters file and its topics.

The topic arguments (and mode) are parameters of the node (ptt_ros/ros/params.py); left empty they keep the
parameters file's values, so the file stays the one place for everything else.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

# launch argument = register_node parameter of the same name: (default, description)
PARAMETER_ARGUMENTS = {
    'mode': ('', "'sequence' (odometry from input_topic) or 'pair' (source_topic to target_topic); "
                 "empty: the parameters file's"),
    'input_topic': ('', "sequence mode: the LiDAR PointCloud2 topic; empty: the parameters file's"),
    'source_topic': ('', "pair mode: the clouds to align; empty: the parameters file's"),
    'target_topic': ('', "pair mode: the clouds to align to; empty: the parameters file's"),
}


def _node(context):
    overrides = {name: LaunchConfiguration(name).perform(context) for name in PARAMETER_ARGUMENTS}
    return [Node(package='ptt_ros', executable='register_node', name='register_node', output='screen',
                 parameters=[LaunchConfiguration('params_file'), {k: v for k, v in overrides.items() if v}])]


def generate_launch_description():
    arguments = [DeclareLaunchArgument(
        'params_file', default_value=PathJoinSubstitution([FindPackageShare('ptt_ros'), 'config',
                                                           'register_node.yaml']),
        description='register_node parameters (ros__parameters YAML); default: the installed config')]
    arguments += [DeclareLaunchArgument(name, default_value=default, description=description)
                  for name, (default, description) in PARAMETER_ARGUMENTS.items()]
    return LaunchDescription(arguments + [OpaqueFunction(function=_node)])
