<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rotor_impact_sim</name>
  <version>0.1.0</version>
  <description>
    Digital twin of a DC-motor-driven unbalanced rotor on a vibrating baseplate with an impact damper:
    a fast compiled model core, a real-time simulator node, and offline analysis tools.
  </description>
  <maintainer email="maintainers@rotor-impact-sim.org">rotor_impact_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- MCAP chunk compression of the recorder's bags (rotor_impact_sim.bag) -->
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The Foxglove relay's WebSocket server (rotor_impact_sim.live.relay). No rosdep key:
       the name is the pip package (setup.py install_requires). -->
  <exec_depend>foxglove-sdk</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/twin.launch.py and `ros2 launch` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- The lint tests run plain flake8 with ament_flake8's plugins and pydocstyle (see setup.cfg);
       test/test_packaging.py builds the package with colcon and checks package.xml with
       catkin_pkg. -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-dask</test_depend>
  <test_depend>python3-distributed</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-flake8-blind-except</test_depend>
  <test_depend>python3-flake8-builtins</test_depend>
  <test_depend>python3-flake8-class-newline</test_depend>
  <test_depend>python3-flake8-comprehensions</test_depend>
  <test_depend>python3-flake8-deprecated</test_depend>
  <test_depend>python3-flake8-import-order</test_depend>
  <test_depend>python3-flake8-quotes</test_depend>
  <test_depend>python3-pydocstyle</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <!-- The bag tests read bags back with two readers independent of ours. These have no rosdep
       keys: the names are the pip packages (setup.py extras_require['test']). -->
  <test_depend>mcap</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>rosbags</test_depend>
  <!-- A WebSocket client of the Foxglove relay in test/test_foxglove_relay.py -->
  <test_depend>python3-websockets</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
