<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rollover_kinematics</name>
  <version>0.1.0</version>
  <description>
    Vehicle kinematics in rollover crash tests from CG accelerometers and angular rate
    sensors (Hu, Neal-Sturgess and Hassan 2006): SAE J211 filtering, quaternion attitude,
    gravity removal and CG displacement, offline and as a streaming ROS 2 graph.
  </description>
  <maintainer email="rollover-kinematics@example.com">rollover_kinematics developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags, mcap and foxglove-sdk have no rosdep keys: pip installs them from
       setup.py's install_requires (`pip install -e .`, or `rosdep` then pip on a ROS
       install); the ROS packages above are never pip requirements. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
