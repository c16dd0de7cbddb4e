"""Start the viewsel_ros verifier node (installed to share/viewsel_ros/launch/).

    ros2 launch viewsel_ros verifier.launch.py model_dir:=/path/to/model camera_topic:=/arm_camera/image_raw
    ros2 launch viewsel_ros verifier.launch.py model_dir:=/path/to/model namespace:=robot1 params_file:=my.yaml
    ros2 launch viewsel_ros verifier.launch.py --show-args      # every argument with its default

The node reads ``params_file`` first (default: the installed ``config/verifier.yaml``, every parameter
with its default) and then the arguments below, which win over the file: launch passes them after it.
``model_dir`` has no default; ``camera_topic`` defaults to "" (a fixed rig: one camera per view, on the
topics the bundle names). ``autostart`` is passed as a parameter of the node: the managed verifier
goes to active at start when true; with ``autostart:=false`` it starts unconfigured and
``ros2 lifecycle set /viewsel_verifier configure`` (then ``activate``) takes it to active. Topics and
services are relative names: ``namespace`` moves them all (``/robot1/task_done``, ``/robot1/verify``, ...).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros import actions
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "viewsel_ros"
NODE_NAME = "viewsel_verifier"  # the node's own default name (viewsel_ros.nodes.verifier.NODE_NAME)


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    return LaunchDescription([
        DeclareLaunchArgument("model_dir", description="model bundle directory (viewsel train ... --out DIR)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the node, its topics and services"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "verifier.yaml"),
                              description="verifier parameter file (YAML); the arguments here override it"),
        DeclareLaunchArgument("camera_topic", default_value="",
                              description="moving camera image topic; empty = fixed rig (the bundle's topics)"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="use /clock (true | false)"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="managed verifier: go to active at start (true | false)"),
        DeclareLaunchArgument("log_level", default_value="info", description="debug | info | warn | error | fatal"),
        # The verifier is a managed (lifecycle) node: LifecycleNode (it needs name and namespace: both
        # are given). With autostart:=false it waits unconfigured: ros2 lifecycle set <node> configure.
        actions.LifecycleNode(
            package=PACKAGE, executable="verifier", name=NODE_NAME, namespace=arg("namespace"),
            parameters=[arg("params_file"), {
                "model_dir": ParameterValue(arg("model_dir"), value_type=str),
                "camera_topic": ParameterValue(arg("camera_topic"), value_type=str),
                "use_sim_time": ParameterValue(arg("use_sim_time"), value_type=bool),
                "autostart": ParameterValue(arg("autostart"), value_type=bool),
            }],
            ros_arguments=["--log-level", arg("log_level")],
            output="screen",
        ),
    ])
