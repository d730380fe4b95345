<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tethered_ukf</name>
  <version>0.1.0</version>
  <description>
    Square-Root Unscented Kalman Filter for the attitude and tether-relative position
    of a tethered unmanned helicopter (Sandino and Bejar), with a simulator, offline
    rosbag2 replay and ROS 2 nodes.
  </description>
  <maintainer email="maintainers@tethered-ukf.org">tethered_ukf maintainers</maintainer>
  <license>Apache-2.0</license>
  <url type="repository">https://github.com/tethered-ukf/tethered_ukf</url>

  <!-- ROS: the nodes, the message packages they publish and subscribe (the message
       classes are imported by type name, tethered_ukf/nodes/common.py), the launch files. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>tf2_ros_py</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python libraries: Debian/Ubuntu packages where rosdep has a key, pip otherwise.
       python3-pygeomag-pip and python3-threadpoolctl-pip are not in ros/rosdistro yet:
       they are defined in rosdep/tethered_ukf.yaml (see the README). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-pygeomag-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>ament_xmllint</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- tethered-ukf bench compares with filterpy's UKF; optional, says so when missing. -->
  <test_depend>python3-filterpy-pip</test_depend>
  <!-- The compiled SR-UKF step (ukf.kernel auto: used when importable, numpy without);
       tested equal to the numpy path. On a flight computer install it for the speed:
       rosdep install ... with this key, or pip's tethered_ukf[fast]. -->
  <test_depend>python3-numba-pip</test_depend>
  <!-- mcap_ros2 (and mcap) decode the written bags independently of rosbags. -->
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>python3-setuptools</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
