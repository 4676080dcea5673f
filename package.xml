<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uosc_ros</name>
  <version>0.1.0</version>
  <description>
    Fault-tolerant operational space control for redundant torque-controlled arms whose
    joints can lose actuation (Lee, Tsagarakis, Lee), with a pybullet hardware emulator.
  </description>
  <maintainer email="uosc-ros@example.com">uosc_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Every key below resolves for Jazzy (test/test_package_xml.py checks them against
       test/data/rosdep-keys-jazzy.txt). DAQP has no rosdep key: it is optional at run
       time (the dynamics QP takes proxsuite, with a warning, when daqp is not importable)
       and installed with pip (README, "With a ROS 2 Jazzy install"). -->

  <!-- ROS 2 -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Robotics libraries released into Jazzy -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>crocoddyl</exec_depend>
  <exec_depend>proxsuite</exec_depend>

  <!-- Python (system packages, and pip keys of rosdep's python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-qpsolvers-pip</exec_depend>
  <!-- the recorder's MCAP writer (pulls in the mcap library) -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
