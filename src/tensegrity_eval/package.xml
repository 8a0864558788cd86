<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tensegrity_eval</name>
  <version>0.1.0</version>
  <description>Robustness evaluation of rolling gaits: gait executor, sampling campaigns, MCAP logs, reports.</description>
  <maintainer email="maintainers@tensegrity-robustness.org">Tensegrity robustness maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>tensegrity_msgs_py</exec_depend>
  <exec_depend>tensegrity_sim</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- rosbags: the CDR codec of the trial logs (a rosdep key installing it with pip) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- pip only (no rosdep key exists): mcap SALib distributed
       mcap: the MCAP writer/reader of the trial logs; SALib: Sobol indices of the study;
       distributed: the optional Dask engine. After rosdep install, in the same Python:
       pip install -c constraints.txt mcap SALib distributed -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
