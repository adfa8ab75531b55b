<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tfnmpc_ros</name>
  <version>0.1.0</version>
  <description>Nonlinear model predictive terrain-following guidance for a tilt-rotor UAV: terrain server,
    NMPC guidance, simulator, MCAP recording and replay.</description>
  <maintainer email="tfnmpc@example.invalid">tfnmpc_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rasterio</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- mcap and mcap-ros2-support (bag recording/replay) and foxglove-sdk (the live view) have no
       rosdep key we know of: they come from PyPI, pinned in requirements.txt. -->
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- Test-only, from PyPI (requirements-test.txt): rosbags, pytest-timeout, colcon-common-extensions,
       websockets. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
