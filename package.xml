<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>viewsel_ros</name>
  <version>0.1.0</version>
  <description>Viewpoint selection for visual failure detection: learns from recorded multi-view trials which camera viewpoint tells task success from failure best, and verifies task outcomes on the robot.</description>
  <maintainer email="viewsel@example.com">viewsel_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module the installed code (viewsel_ros/, launch/) imports has its rosdep key here;
       test/test_package_deps.py walks every import and fails naming any that is missing.
       ROS 2 Jazzy (apt: /opt/ros/jazzy). rclpy 7.1.1 is Jazzy's first release and the floor: no rclpy
       API newer than it is used (timer autostart, rclpy.event_handler, post-set parameter callbacks
       are all in 7.1.1). -->
  <buildtool_depend>python3-setuptools</buildtool_depend>
  <!-- the compiled SVM solver and forest node kernel (viewsel_ros/learn/smo_loop.c, forest_node.c, plain
       CPython extensions): Python's headers and a C compiler (build-essential, on every ROS 2 development machine) -->
  <build_depend>python3-dev</build_depend>

  <exec_depend version_gte="7.1.1">rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- the managed verifier: rclpy.lifecycle serves the lifecycle_msgs services (~/change_state, ~/get_state) -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the launch files (share/viewsel_ros/launch) and `ros2 launch` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- apt packages of Ubuntu 24.04 (numpy 1.26, scikit-learn 1.4.1 with scipy and threadpoolctl,
       OpenCV 4.6, PyYAML 6.0.1): one source of each, never a pip copy -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- scikit-image: the photo textures of the simulated rig (sim_rig, viewsel simulate) -->
  <exec_depend>python3-skimage</exec_depend>

  <!-- pip-only: rosdep installs these with pip (PIP_BREAK_SYSTEM_PACKAGES=1, README "The ROS way");
       none of their releases requires numpy 2, so the apt numpy stays. Floors: requirements/robot.txt.
       rosbags also brings backports.zstd (imported on Python < 3.14). mujoco: the simulated rig. -->
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <!-- the optional behaviour-tree client viewsel_ros.executive (the core never imports it) -->
  <exec_depend>py_trees</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <!-- pip-only: mcap + mcap-ros2-support write the tests' MCAP fixtures -->
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
