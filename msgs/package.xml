<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mas_msgs</name>
  <version>0.1.0</version>
  <description>
    Message types of mas-consensus (distributed adaptive consensus of a leader and
    followers): AgentState, Control and ControllerState. The same directory is also the
    Rust crate mas_msgs, whose hand-written CDR types must stay byte-identical to these.
  </description>
  <maintainer email="maintainers@mas-consensus.org">mas-consensus maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <build_depend>builtin_interfaces</build_depend>
  <build_depend>rosidl_default_generators</build_depend>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
