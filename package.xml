<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gem_occ_ros</name>
  <version>0.1.0</version>
  <description>GEM-Occ online semantic Gaussian occupancy mapping for ROS 2: semantic Gaussian evidence,
    free-space ray evidence, causal fusion into a hierarchical memory, occupancy queries.</description>
  <maintainer email="gem-occ@example.invalid">gem_occ_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every ROS package the code imports (test/test_package.py checks them against the imports). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>gem_occ_interfaces</exec_depend>
  <!-- launch/gem_occ.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python libraries with rosdep keys (the versions tested are the ones requirements.txt pins). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- From pip (requirements.txt), not rosdep: rosbags (its rosdep key python3-rosbags-pip is itself a pip
       install), mcap (no rosdep key), and the benchmark and simulator libraries pyoctomap and embreex (no rosdep
       keys). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
