<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mas_sync_ros</name>
  <version>0.1.0</version>
  <description>
    Leader-follower synchronization of multi-agent systems over links that fail and are
    repaired at random, with the network transformation mapping (reachability-filtered
    coupling): a ROS-free numerical core, a centralized simulator and rclpy nodes.
  </description>
  <!-- No real maintainer address exists yet: this one is a placeholder (.invalid). -->
  <maintainer email="maintainers@mas-sync-ros.invalid">mas_sync_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- What mas_sync_ros imports, and nothing else. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- mas-sync report (optional: the rest runs without it). -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The monitor's bag and mas-sync bag-recover also use the PyPI packages mcap (>= 1.6: it
       writes and reads the MCAP file) and rosbags (message definitions, CDR); both optional:
       without them no bag is recorded.  We found no rosdep key for either, so they are not
       declared here; scripts/setup_env.sh installs them with pip (setup.py extra "bag"). -->
  <!-- Parquet traces (mas-sync simulate from 250,000 rows on, core/tracefile.py) use the PyPI
       package pyarrow; no rosdep key found either, so scripts/setup_env.sh installs it with pip
       (setup.py extra "parquet"); without it traces are CSV only. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
