"""The simulated rig and the verifier on a bundle, wired as ``make demo`` wires them (installed to
share/viewsel_ros/launch/).

    viewsel demo --out demo_out                                   # or: viewsel train ... --out demo_out/model
    ros2 launch viewsel_ros sim_demo.launch.py model_dir:=demo_out/model
    ros2 service call /run_trial std_srvs/srv/Trigger             # one fresh physics trial
    ros2 topic echo /verdict                                      # its verdict (DiagnosticStatus)

``sim_rig`` (MuJoCo, offscreen) publishes its moving camera on ``camera/image``, serves
``request_pose`` (nav_msgs/srv/GetPlan) and publishes ``task_done`` / ``outcome`` per trial; the verifier
(``verifier.launch.py``, included) listens on ``camera/image`` and ``task_done`` in the same namespace,
so the two meet with no remapping. ``autoplay:=true`` runs a trial every ``period_s`` instead of
waiting for ``run_trial``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "viewsel_ros"
SIM_RIG_NAME = "viewsel_sim_rig"  # the node's own default name (viewsel_ros.nodes.sim_rig.NODE_NAME)
CAMERA_TOPIC = "camera/image"     # sim_rig's camera_topic (config/sim_rig.yaml) = the verifier's


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    arg = LaunchConfiguration
    return LaunchDescription([
        DeclareLaunchArgument("model_dir", description="model bundle directory (`viewsel demo`: demo_out/model)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of both nodes"),
        DeclareLaunchArgument("scene", default_value="insertion", description="MuJoCo scene: insertion | two_sided"),
        DeclareLaunchArgument("seed", default_value="1", description="seed of the simulated trial sequence"),
        DeclareLaunchArgument("autoplay", default_value="false",
                              description="run a trial every period_s (true | false)"),
        DeclareLaunchArgument("period_s", default_value="2.0", description="autoplay period (s)"),
        DeclareLaunchArgument("log_level", default_value="info", description="debug | info | warn | error | fatal"),
        Node(
            package=PACKAGE, executable="sim_rig", name=SIM_RIG_NAME, namespace=arg("namespace"),
            parameters=[os.path.join(share, "config", "sim_rig.yaml"), {
                "scene": ParameterValue(arg("scene"), value_type=str),
                "seed": ParameterValue(arg("seed"), value_type=int),
                "autoplay": ParameterValue(arg("autoplay"), value_type=bool),
                "period_s": ParameterValue(arg("period_s"), value_type=float),
                "camera_topic": CAMERA_TOPIC,
            }],
            ros_arguments=["--log-level", arg("log_level")],
            output="screen",
        ),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(share, "launch", "verifier.launch.py")),
            launch_arguments={
                "model_dir": arg("model_dir"),
                "namespace": arg("namespace"),
                "camera_topic": CAMERA_TOPIC,
                "log_level": arg("log_level"),
            }.items(),
        ),
    ])
