<?xml version="1.0"?>
<!-- The estimator alone, on the flight computer:
       ros2 launch tethered_ukf estimator.launch.xml
       ros2 launch tethered_ukf estimator.launch.xml namespace:=uav1 params_file:=/etc/uav1.yaml
     Its topics are relative (imu/data, tethered_ukf/odom, ...), so they follow the namespace;
     the shipped parameter file is keyed "/**" and applies under any namespace. -->
<launch>
  <arg name="namespace" default=""
       description="Namespace of the node and of its relative topics (empty: the root)"/>
  <arg name="params_file" default="$(find-pkg-share tethered_ukf)/config/estimator.yaml"
       description="ROS 2 parameter file of the estimator (schema: tethered_ukf/config.py)"/>
  <arg name="use_sim_time" default="false"
       description="true: run on /clock (beside sim_node or bag_player --clock)"/>

  <node pkg="tethered_ukf" exec="estimator_node" name="estimator_node"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
  </node>
</launch>
