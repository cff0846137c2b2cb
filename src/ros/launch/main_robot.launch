<!-- The main robot of a team: dgmap_node (slam_gmapping's interface) with its per-particle scan
     matching shared with helper robots (each running helper_robot.launch). For example, with two
     helpers reachable as robot2 and robot3:
       roslaunch dgmap main_robot.launch secret_key:=main.key \
           workers:=tcp://robot2:5600@robot2.pub,tcp://robot3:5600@robot3.pub
     or, to use this computer's other cores instead: roslaunch dgmap main_robot.launch spawn_workers:=2
     The arguments mean what dgmap run's options of the same names mean (README.md). -->
<launch>
  <arg name="scan_topic" default="scan"/>
  <!-- stateful (particles stay on the helpers; maps move only after resampling) or stateless. -->
  <arg name="mode" default="stateful"/>
  <!-- The helpers' endpoints, comma-separated, as this robot reaches them, each with its public
       key as ENDPOINT@FILE.pub (docs/SECURITY.md). -->
  <arg name="workers" default=""/>
  <!-- This robot's NAME.key (dgmap keygen NAME), or insecure:=true for plaintext links. -->
  <arg name="secret_key" default=""/>
  <arg name="insecure" default="false"/>
  <!-- Worker processes to start on 127.0.0.1 (and stop at the end). -->
  <arg name="spawn_workers" default="0"/>
  <!-- Matching threads of this robot (its own share of the particles). -->
  <arg name="local_workers" default="1"/>
  <!-- stateful: "auto" (measured and balanced) or particles per helper, e.g. 10,10. -->
  <arg name="split" default="auto"/>
  <!-- Each live helper this robot sent nothing for this long is pinged (docs/SECURITY.md). -->
  <arg name="heartbeat_ms" default="1000"/>
  <arg name="particles" default="30"/>
  <arg name="seed" default="0"/>
  <arg name="scan_queue_size" default="100"/>
  <arg name="trajectory_file" default=""/>

  <include file="$(find dgmap)/launch/slam_gmapping.launch">
    <arg name="scan_topic" value="$(arg scan_topic)"/>
    <arg name="mode" value="$(arg mode)"/>
    <arg name="workers" value="$(arg workers)"/>
    <arg name="secret_key" value="$(arg secret_key)"/>
    <arg name="insecure" value="$(arg insecure)"/>
    <arg name="spawn_workers" value="$(arg spawn_workers)"/>
    <arg name="local_workers" value="$(arg local_workers)"/>
    <arg name="split" value="$(arg split)"/>
    <arg name="heartbeat_ms" value="$(arg heartbeat_ms)"/>
    <arg name="particles" value="$(arg particles)"/>
    <arg name="seed" value="$(arg seed)"/>
    <arg name="scan_queue_size" value="$(arg scan_queue_size)"/>
    <arg name="trajectory_file" value="$(arg trajectory_file)"/>
  </include>
</launch>
