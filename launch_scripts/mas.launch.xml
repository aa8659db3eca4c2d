<?xml version="1.0"?>
<!--
  ROS 2 launch file equivalent to launch_scripts/launch.sh for the paper's example (4 followers):
  one process per agent, each a ROS 2 node. Build first (cargo build -\-release), then:

    ros2 launch launch_scripts/mas.launch.xml
    ros2 launch launch_scripts/mas.launch.xml scenario:=/abs/path/my.toml out:=results/mine

  It runs what `launch_scripts/launch.sh launch_scripts/scenarios/paper.toml -\-dry-run` prints,
  less launch.sh's supervision (-\-progress, -\-nice, the cores); tests/tests/ros2_launch.rs
  checks that. For another number of followers add or remove follower entries to match that
  plan. Every node accepts the usual ROS arguments, e.g. -p dropped_links:=[2] -r __ns:=/fleet.
-->
<launch>
  <arg name="scenario" default="$(dirname)/scenarios/paper.toml" description="scenario TOML read by every node"/>
  <arg name="bin" default="$(dirname)/../target/release" description="where the mas-consensus binaries are"/>
  <arg name="out" default="results/launch" description="report directory of the recorder"/>

  <executable cmd="$(var bin)/recorder --scenario $(var scenario) --out $(var out) --ros-args -r __node:=recorder" name="recorder" output="screen"/>
  <executable cmd="$(var bin)/leader --scenario $(var scenario) --ros-args -r __node:=leader" name="leader" output="screen"/>
  <executable cmd="$(var bin)/follower --scenario $(var scenario) --index 1 --ros-args -r __node:=follower_1" name="follower_1" output="screen"/>
  <executable cmd="$(var bin)/follower --scenario $(var scenario) --index 2 --ros-args -r __node:=follower_2" name="follower_2" output="screen"/>
  <executable cmd="$(var bin)/follower --scenario $(var scenario) --index 3 --ros-args -r __node:=follower_3" name="follower_3" output="screen"/>
  <executable cmd="$(var bin)/follower --scenario $(var scenario) --index 4 --ros-args -r __node:=follower_4" name="follower_4" output="screen"/>
  <executable cmd="$(var bin)/plant --scenario $(var scenario) --ros-args -r __node:=plant" name="plant" output="screen"/>
</launch>
