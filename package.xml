<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fliptail</name>
  <version>0.1.0</version>
  <description>Natural-oscillation control of a multi-link swimmer (Chen, Iwasaki, Zhu): model, entrainment law (12), simulator, controller and designer nodes.</description>
  <maintainer email="fliptail@example.com">fliptail developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the compiled RK4 step of the plants (fliptail_sim/kernels.py); pip: numba -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- bags: written and read with rosbags (pip: rosbags) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- the MuJoCo world (fliptail_sim/mujoco_world.py, model: mujoco); pip: mujoco, rosdep key python3-mujoco-pip
       (on Noble run rosdep with PIP_BREAK_SYSTEM_PACKAGES=1) -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <!-- progress bars of the long commands (study, reproduce, simulate) -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- the entry script finds config/ in the installed share directory -->
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- optional: the scheduler option of fliptail robustness runs on Dask distributed (Debian: python3-distributed; pip:
       distributed); test/test_robustness.py starts a local cluster with it -->
  <test_depend>python3-distributed</test_depend>
  <!-- test/test_graph.py reads bags back with the mcap library (pip: mcap), a reader independent of rosbags;
       we know of no rosdep key for it: pip install mcap -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
