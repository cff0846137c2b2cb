<!-- dgmap_node in place of gmapping's slam_gmapping: the node keeps slam_gmapping's name, topics
     (scan in; map, map_metadata, ~entropy out), dynamic_map service, tf frames and parameters.
     To switch an existing launch file, change pkg="gmapping" type="slam_gmapping" to
     pkg="dgmap" type="dgmap_node"; the params below can stay as they are.
     Every value below is the default (slam_gmapping's, except maxUrange/maxRange: see
     README-ros.md). Run: roslaunch dgmap slam_gmapping.launch [scan_topic:=base_scan] -->
<launch>
  <arg name="scan_topic" default="scan"/>
  <!-- Ours: where the per-particle matching runs (classical: in this process); as dgmap run's
       mode, workers, local_workers, spawn_workers and split (README.md, main_robot.launch). -->
  <arg name="mode" default="classical"/>
  <arg name="workers" default=""/>
  <arg name="local_workers" default="0"/>
  <!-- Ours: the links to workers (docs/SECURITY.md): workers as ENDPOINT@FILE.pub and this
       robot's NAME.key from `dgmap keygen NAME`, or insecure:=true for plaintext. -->
  <arg name="secret_key" default=""/>
  <arg name="insecure" default="false"/>
  <arg name="spawn_workers" default="0"/>
  <arg name="split" default="auto"/>
  <!-- A live worker this robot sent nothing for this long is pinged (it keeps our session). -->
  <arg name="heartbeat_ms" default="1000"/>
  <arg name="particles" default="30"/>
  <arg name="seed" default="0"/>
  <!-- Ours: scans waiting for the filter before the oldest is dropped (its odometry is kept). -->
  <arg name="scan_queue_size" default="100"/>
  <!-- Ours: write the final trajectory (TUM, one pose per scan) here at shutdown; "" = don't. -->
  <arg name="trajectory_file" default=""/>

  <node pkg="dgmap" type="dgmap_node" name="slam_gmapping" output="screen">
    <remap from="scan" to="$(arg scan_topic)"/>

    <!-- Frames and publishing. -->
    <param name="base_frame" value="base_link"/>
    <param name="odom_frame" value="odom"/>
    <param name="map_frame" value="map"/>
    <param name="map_update_interval" value="5.0"/>
    <param name="transform_publish_period" value="0.05"/>
    <param name="tf_delay" value="0.05"/>
    <param name="throttle_scans" value="1"/>
    <param name="occ_thresh" value="0.25"/>

    <!-- Laser model and scan matcher. maxUrange/maxRange 0: the laser's range_max. -->
    <param name="maxUrange" value="0.0"/>
    <param name="maxRange" value="0.0"/>
    <param name="sigma" value="0.05"/>
    <param name="kernelSize" value="1"/>
    <param name="lstep" value="0.05"/>
    <param name="astep" value="0.05"/>
    <param name="iterations" value="5"/>
    <param name="lsigma" value="0.075"/>
    <param name="ogain" value="3.0"/>
    <param name="lskip" value="0"/>
    <param name="minimumScore" value="0.0"/>

    <!-- Odometry error model. -->
    <param name="srr" value="0.1"/>
    <param name="srt" value="0.2"/>
    <param name="str" value="0.1"/>
    <param name="stt" value="0.2"/>

    <!-- When the filter updates, and the particles. -->
    <param name="linearUpdate" value="1.0"/>
    <param name="angularUpdate" value="0.5"/>
    <param name="temporalUpdate" value="-1.0"/>
    <param name="resampleThreshold" value="0.5"/>
    <param name="particles" value="$(arg particles)"/>

    <!-- The map: delta is the cell size; the grid grows as needed, xmin… only say where it
         starts. -->
    <param name="xmin" value="-100.0"/>
    <param name="ymin" value="-100.0"/>
    <param name="xmax" value="100.0"/>
    <param name="ymax" value="100.0"/>
    <param name="delta" value="0.05"/>

    <!-- The improved proposal's sampling (unused unless improved_proposal is true, as in
         slam_gmapping, where they are dead). -->
    <param name="llsamplerange" value="0.01"/>
    <param name="llsamplestep" value="0.01"/>
    <param name="lasamplerange" value="0.005"/>
    <param name="lasamplestep" value="0.005"/>

    <!-- dgmap's own. -->
    <param name="mode" value="$(arg mode)"/>
    <param name="workers" value="$(arg workers)"/>
    <param name="local_workers" value="$(arg local_workers)"/>
    <param name="secret_key" value="$(arg secret_key)"/>
    <param name="insecure" value="$(arg insecure)"/>
    <param name="spawn_workers" value="$(arg spawn_workers)"/>
    <param name="split" value="$(arg split)"/>
    <param name="heartbeat_ms" value="$(arg heartbeat_ms)"/>
    <param name="scan_queue_size" value="$(arg scan_queue_size)"/>
    <param name="seed" value="$(arg seed)"/>
    <param name="trajectory_file" value="$(arg trajectory_file)"/>
  </node>
</launch>
