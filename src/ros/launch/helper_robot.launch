<!-- A helper robot of a team: `dgmap worker`, which lends this computer's CPU to main robots
     (main_robot.launch) for their scan matching, Stateless and Stateful alike. It needs no
     roscore traffic; roslaunch only starts and stops it (SIGINT, SIGTERM). Its links are CURVE
     (docs/SECURITY.md): its NAME.key from `dgmap keygen NAME` and a directory of the main robots'
     .pub files, or insecure:=true for plaintext.
       roslaunch dgmap helper_robot.launch secret_key:=helper.key allow_keys:=mains/ [endpoint:=tcp://*:5600] [threads:=1] -->
<launch>
  <!-- Where to listen; the main robots name this computer's address and the port. -->
  <arg name="endpoint" default="tcp://*:5600"/>
  <arg name="threads" default="1"/>
  <!-- Map patches kept for main robots beyond those its maps hold. -->
  <arg name="cache_mb" default="32"/>
  <!-- A main robot silent this long (a live one pings every second) loses its session here. -->
  <arg name="session_idle_s" default="10"/>

  <arg name="secret_key" default=""/>
  <arg name="allow_keys" default=""/>
  <arg name="insecure" default="false"/>

  <node pkg="dgmap" type="dgmap" name="dgmap_worker" output="screen" unless="$(arg insecure)"
        args="worker --endpoint $(arg endpoint) --threads $(arg threads) --cache-mb $(arg cache_mb) --session-idle-s $(arg session_idle_s) --secret-key $(arg secret_key) --allow-keys $(arg allow_keys)"/>
  <node pkg="dgmap" type="dgmap" name="dgmap_worker" output="screen" if="$(arg insecure)"
        args="worker --endpoint $(arg endpoint) --threads $(arg threads) --cache-mb $(arg cache_mb) --session-idle-s $(arg session_idle_s) --insecure"/>
</launch>
