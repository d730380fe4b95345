<?xml version="1.0"?>
<!-- The simulated pipeline: sim_node publishes a simulated flight and /clock, the
     estimator runs on that clock, and the recorder optionally writes both to a bag.
       ros2 launch tethered_ukf sim_pipeline.launch.xml
       ros2 launch tethered_ukf sim_pipeline.launch.xml scenario:=hover seed:=3 \
           real_time_factor:=3.0 record:=true record_dir:=run1
       ros2 launch tethered_ukf sim_pipeline.launch.xml scenario:=experiment2 closed_loop:=true
     tethered-ukf demo runs the same nodes as separate processes and scores them (demo
     scenario experiment2 adds controller_node, as closed_loop does here). -->
<launch>
  <arg name="namespace" default=""
       description="Namespace of every node and of their relative topics (/clock stays global)"/>
  <arg name="scenario" default="experiment1"
       description="A scenario name in config/ (experiment1, experiment2, hover) or a file"/>
  <arg name="seed" default="1" description="Seed of the simulated sensor errors and gusts"/>
  <arg name="real_time_factor" default="1.0"
       description="Simulated seconds per wall-clock second (0: as fast as possible)"/>
  <arg name="wait_for_subscribers" default="1"
       description="sim_node starts once imu/data has this many subscribers (the estimator)"/>
  <arg name="sim_params_file" default="$(find-pkg-share tethered_ukf)/config/sim.yaml"
       description="ROS 2 parameter file of the simulator (tethered_ukf/sim/parameters.py)"/>
  <arg name="params_file" default="$(find-pkg-share tethered_ukf)/config/estimator.yaml"
       description="ROS 2 parameter file of the estimator (tethered_ukf/config.py)"/>
  <arg name="closed_loop" default="false"
       description="true: controller_node flies the helicopter on the estimate (a scenario with feedback: estimate, experiment2)"/>
  <arg name="record" default="false"
       description="true: record the estimates and the simulated truth to record_dir"/>
  <arg name="record_dir" default="tethered_ukf_sim_run"
       description="Bag directory the recorder creates (it must not exist yet)"/>

  <node pkg="tethered_ukf" exec="sim_node" name="sim_node"
        namespace="$(var namespace)" output="screen">
    <param from="$(var sim_params_file)"/>
    <param name="scenario" value="$(var scenario)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="real_time_factor" value="$(var real_time_factor)"/>
    <param name="wait_for_subscribers" value="$(var wait_for_subscribers)"/>
  </node>

  <node pkg="tethered_ukf" exec="estimator_node" name="estimator_node"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="true"/>
  </node>

  <node pkg="tethered_ukf" exec="controller_node" name="controller_node"
        namespace="$(var namespace)" output="screen" if="$(var closed_loop)">
    <param name="use_sim_time" value="true"/>
  </node>

  <node pkg="tethered_ukf" exec="recorder" name="recorder" namespace="$(var namespace)"
        output="screen" if="$(var record)"
        args="--out $(var record_dir) --discovery-timeout 30 --topics tethered_ukf/odom tethered_ukf/pose tethered_ukf/tether sim/truth/odom sim/truth/tether sim/truth/biases">
    <param name="use_sim_time" value="true"/>
  </node>
</launch>
