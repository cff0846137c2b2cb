#!/usr/bin/python3
"""dgmap_node against a real roscore and `rosbag play` (ctest: ros_node_test).

Starts roscore on 127.0.0.1 (a free port, a private ROS_HOME), launches the node through the
example launch file (`roslaunch dgmap slam_gmapping.launch`), plays the first DURATION seconds of
the Intel bag with --clock, and checks that /map (and map_metadata, dynamic_map) arrives with a
plausible size and 0.05 m cells, that map -> odom is broadcast on /tf, and that ~entropy is
published. After stopping the node it compares the node's final trajectory with `dgmap run` on the
same scans with the launch file's parameters. Every process it starts is stopped by its PID (and
its process group), also on failure.

Needs Debian's python3 (rospy, rosbag, rosgraph): run with /usr/bin/python3.
"""

import argparse
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

# Tolerances of the trajectory comparison (see README-ros.md, "How it is tested"). The node and
# `dgmap run` feed the same core the same scans with the same seed; their odometry differs only in
# how it is interpolated at the scan stamp (tf2 at the exact stamp, dgmap's bag reader at stamps
# rounded to the microsecond), by ~1e-9 m. Measured: 1.4e-6 m and 5e-8 rad, which is the TUM
# files' rounding (%.6f m, %.9f quaternion). The tolerances sit 70x above that and below the
# smallest move the hill climber can make (lstep and astep / 2^iterations = 1.6 mm, 1.6 mrad), so
# any difference in what the filter did (a dropped or extra scan, other odometry, another mount,
# other parameters) fails the test.
POSITION_TOLERANCE = 1e-4  # metres
ANGLE_TOLERANCE = 1e-5  # radians
# Scans at the end of the played window whose odometry lies after it cannot be interpolated.
MAX_END_DROPS = 2
SKIP = 77  # ctest's SKIP_RETURN_CODE


def log(message):
    print("node_test: " + message, flush=True)


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """The processes this test started; each gets its own session so its group id is its PID."""

    def __init__(self, env, directory):
        self.env = env
        self.directory = directory
        self.started = []

    def start(self, name, command):
        output = open(os.path.join(self.directory, name + ".log"), "w")
        process = subprocess.Popen(command, env=self.env, stdout=output, stderr=subprocess.STDOUT,
                                   start_new_session=True)
        process.name = name
        process.output_path = output.name
        self.started.append(process)
        log("started %s (pid %d): %s" % (name, process.pid, " ".join(command)))
        return process

    @staticmethod
    def stop(process, grace=30.0):
        """SIGINT (what roslaunch and roscore shut down cleanly on), then SIGTERM, then SIGKILL;
        finally SIGKILL for anything left in the process's own group (rosmaster, rosout)."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if process.poll() is not None:
                break
            process.send_signal(sig)
            try:
                process.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                log("%s (pid %d) did not stop on %s" % (process.name, process.pid, sig.name))
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def stop_all(self):
        for process in reversed(self.started):
            self.stop(process)


def wait_for(what, condition, timeout, interval=0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError("timed out after %.0f s waiting for %s" % (timeout, what))


def read_tum(path):
    poses = []
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            stamp, x, y, _z, _qx, _qy, qz, qw = (float(v) for v in line.split())
            poses.append((stamp, x, y, 2.0 * math.atan2(qz, qw)))
    return poses


def angle_difference(a, b):
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


def launch_parameters(env, directory, launch_file="slam_gmapping.launch", launch_args=()):
    """The node's private parameters as the launch file sets them (roslaunch --dump-params),
    written as a `dgmap run --config` file, so that both runs use the same parameters."""
    import yaml
    where = [launch_file] if os.path.isabs(launch_file) else ["dgmap", launch_file]
    dump = subprocess.run(["roslaunch", "--dump-params"] + where + list(launch_args),
                          env=env, check=True, capture_output=True, text=True).stdout
    node_only = {"trajectory_file", "tf_timeout", "spawn_workers", "worker_program"}
    parameters = {}
    for name, value in yaml.safe_load(dump).items():
        prefix = "/slam_gmapping/"
        if name.startswith(prefix) and name[len(prefix):] not in node_only:
            parameters[name[len(prefix):]] = value
    path = os.path.join(directory, "launch_parameters.yaml")
    with open(path, "w") as f:
        for name, value in sorted(parameters.items()):
            f.write("%s: %s\n" % (name, '""' if value == "" else value))
    return path, parameters


def played_scan_stamps(bag_path, duration):
    """Header stamps of the /scan messages `rosbag play -u DURATION` plays."""
    import rosbag
    import rospy
    with rosbag.Bag(bag_path) as bag:
        start = bag.get_start_time()
        end = rospy.Time.from_sec(start + duration)
        stamps = []
        for _topic, message, _t in bag.read_messages(topics=["/scan"], end_time=end):
            stamps.append(message.header.stamp.to_sec())
    return stamps


class Observer:
    """What the test sees of the node on the ROS graph."""

    def __init__(self):
        import rospy
        from nav_msgs.msg import MapMetaData, OccupancyGrid
        from std_msgs.msg import Float64, UInt64
        from tf2_msgs.msg import TFMessage
        self.lock = threading.Lock()
        self.maps = 0
        self.last_map = None
        self.metadata = None
        self.map_to_odom = []
        self.entropy = []
        self.dropped = None
        rospy.Subscriber("/map", OccupancyGrid, self.on_map, queue_size=2)
        rospy.Subscriber("/map_metadata", MapMetaData, self.on_metadata, queue_size=2)
        rospy.Subscriber("/tf", TFMessage, self.on_tf, queue_size=1000)
        rospy.Subscriber("/slam_gmapping/entropy", Float64, self.on_entropy, queue_size=1000)
        rospy.Subscriber("/slam_gmapping/dropped_scans", UInt64, self.on_dropped, queue_size=10)

    def on_map(self, message):
        with self.lock:
            self.maps += 1
            self.last_map = message

    def on_metadata(self, message):
        with self.lock:
            self.metadata = message

    def on_tf(self, message):
        import rospy
        now = rospy.get_rostime().to_sec()
        for transform in message.transforms:
            if transform.header.frame_id == "map" and transform.child_frame_id == "odom":
                with self.lock:
                    self.map_to_odom.append((transform, now))

    def on_entropy(self, message):
        with self.lock:
            self.entropy.append(message.data)

    def on_dropped(self, message):
        with self.lock:
            self.dropped = message.data


def node_summary(node_log, path):
    """(received, added, processed, odometry only, dropped) from the node's final summary."""
    # The last one: every warning about a drop carries the running totals too.
    summaries = list(re.finditer(r"(\d+) scans received, .*? (\d+) added to the filter \((\d+) "
                                 r"processed, (\d+) dropped ones as odometry only\), (\d+) "
                                 r"dropped \(.*", node_log))
    assert summaries, "no summary in the node's log, see " + path
    summary = summaries[-1]
    log("node: " + summary.group(0).replace("\x1b[0m", ""))
    return tuple(int(summary.group(i)) for i in range(1, 6))


def node_subscribed(master):
    _publishers, subscribers, _services = master.getSystemState()
    topics = {topic for topic, nodes in subscribers if "/slam_gmapping" in nodes}
    return {"/scan", "/tf", "/tf_static"} <= topics


def check_map(observer, dynamic_map):
    with observer.lock:
        grid, metadata, count = observer.last_map, observer.metadata, observer.maps
    assert grid is not None, "no /map received"
    info = grid.info
    log("/map: %d message(s), last %d x %d cells of %.3f m, origin (%.2f, %.2f), frame '%s'"
        % (count, info.width, info.height, info.resolution, info.origin.position.x,
           info.origin.position.y, grid.header.frame_id))
    assert abs(info.resolution - 0.05) < 1e-6, "resolution %g, expected 0.05" % info.resolution
    assert grid.header.frame_id == "map", grid.header.frame_id
    # The Intel lab is about 30 m x 30 m; the first minutes cover a part of it.
    assert 100 <= info.width <= 2000 and 100 <= info.height <= 2000, (info.width, info.height)
    assert len(grid.data) == info.width * info.height
    values = set(grid.data)
    assert values <= {-1, 0, 100}, "values other than -1/0/100: %s" % sorted(values - {-1, 0, 100})
    occupied = sum(1 for v in grid.data if v == 100)
    free = sum(1 for v in grid.data if v == 0)
    log("/map: %d occupied, %d free cells (%.0f m² known)" % (occupied, free,
                                                             (occupied + free) * 0.0025))
    assert occupied > 500 and free > 20000, "the map holds almost nothing"
    assert metadata is not None, "no /map_metadata received"
    assert (metadata.width, metadata.height) == (info.width, info.height) or count > 1
    assert dynamic_map.map.info.width > 0 and abs(dynamic_map.map.info.resolution - 0.05) < 1e-6


def check_transform(observer, tf_delay):
    with observer.lock:
        received = list(observer.map_to_odom)
    assert received, "map -> odom was never broadcast on /tf"
    transforms = [t for t, _ in received]
    stamps = [t.header.stamp.to_sec() for t in transforms]
    # Future-dated by tf_delay: ahead of the (simulated) time at which it arrives here.
    ahead = sorted(t.header.stamp.to_sec() - now for t, now in received if now > 0)
    median_ahead = ahead[len(ahead) // 2] if ahead else float("nan")
    log("map -> odom: stamps %.3f s ahead of the clock at arrival (median; tf_delay %.3f)"
        % (median_ahead, tf_delay))
    # (Upper bound loose: the node and this test see /clock ticks at slightly different times.)
    assert 0.0 < median_ahead <= tf_delay + 0.1, "map -> odom is not future-dated by tf_delay"
    last = transforms[-1].transform
    log("map -> odom: %d broadcasts, last translation (%.3f, %.3f), rotation z %.4f w %.4f"
        % (len(transforms), last.translation.x, last.translation.y, last.rotation.z,
           last.rotation.w))
    assert all(math.isfinite(v) for v in (last.translation.x, last.translation.y,
                                          last.rotation.z, last.rotation.w))
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), "map -> odom stamps go back"
    # Stamped in bag time (use_sim_time), not wall time.
    assert 9.7e8 < stamps[-1] < 9.8e8, "map -> odom stamp %.3f is not bag time" % stamps[-1]


def compare_trajectories(node, run):
    """Max position and angle differences on the common stamps; the stamps must be the same."""
    assert len(run) == len(node), "dgmap run wrote %d poses, the node %d" % (len(run), len(node))
    worst_position, worst_angle, worst_index = 0.0, 0.0, -1
    for i, (a, b) in enumerate(zip(node, run)):
        assert abs(a[0] - b[0]) <= 1.5e-6, "pose %d: stamps %.6f and %.6f" % (i, a[0], b[0])
        position = math.hypot(a[1] - b[1], a[2] - b[2])
        angle = abs(angle_difference(a[3], b[3]))
        if position > worst_position:
            worst_position, worst_index = position, i
        worst_angle = max(worst_angle, angle)
    return worst_position, worst_angle, worst_index


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    datasets = os.environ.get("DGMAP_DATASETS") or os.path.join(here, "..", "..", "..", "shared",
                                                                "datasets")
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dgmap", required=True, help="the dgmap program")
    parser.add_argument("--node", required=True, help="the dgmap_node program")
    parser.add_argument("--package-path", required=True, help="BUILD/ros_package")
    parser.add_argument("--bag", default=os.path.join(datasets, "intel", "intel.orig.bag"))
    parser.add_argument("--duration", type=float, default=300.0, help="bag seconds to play")
    parser.add_argument("--rate", type=float, default=4.0, help="rosbag play -r")
    parser.add_argument("--keep", action="store_true", help="keep the temporary directory")
    parser.add_argument("--case", choices=("basic", "realtime"), default="basic",
                        help="basic: the node against dgmap run; realtime: classical against Stateful "
                             "with two spawned helpers on weak robots (needs root and CPU cgroups)")
    args = parser.parse_args()
    for path in (args.dgmap, args.node, args.bag):
        if not os.path.exists(path):
            log("missing: " + path)
            return 1

    started = time.monotonic()
    directory = tempfile.mkdtemp(prefix="dgmap_node_test_")
    port = free_port()
    env = dict(os.environ)
    env.update({
        "PATH": "/usr/bin:" + env.get("PATH", ""),
        "ROS_MASTER_URI": "http://127.0.0.1:%d" % port,
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": directory,
        "ROS_LOG_DIR": os.path.join(directory, "log"),
        "ROS_PACKAGE_PATH": os.path.abspath(args.package_path) + ":/usr/share",
        "PYTHONUNBUFFERED": "1",
    })
    env.pop("ROS_HOSTNAME", None)
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_LOG_DIR",
                                           "ROS_PACKAGE_PATH")})
    os.environ.pop("ROS_HOSTNAME", None)
    processes = Processes(env, directory)
    ok = False
    skipped = False
    try:
        import rosgraph

        processes.start("roscore", ["roscore", "-p", str(port)])
        master = rosgraph.Master("/dgmap_node_test")
        wait_for("roscore", lambda: _master_up(master), 30.0)
        master.setParam("/use_sim_time", True)

        if args.case == "realtime":
            try:
                ok = realtime_case(args, env, directory, processes, master)
            except Skip as reason:
                log("skipped: %s" % reason)
                skipped = True
                ok = True
        else:
            basic_case(args, env, directory, processes, master)
            ok = True
    finally:
        try:
            import rospy
            if rospy.core.is_initialized():
                rospy.signal_shutdown("test done")
        except Exception:  # the test's own ROS node is best-effort to stop
            pass
        processes.stop_all()
        log("%s in %.1f s; files in %s" % ("passed" if ok else "FAILED",
                                           time.monotonic() - started, directory))
        if ok and not args.keep:
            import shutil
            shutil.rmtree(directory, ignore_errors=True)
    return (SKIP if skipped else 0) if ok else 1


def basic_case(args, env, directory, processes, master):
    """The node against `dgmap run` on the same scans, and its topics, service and tf."""
    import rospy
    from nav_msgs.srv import GetMap
    node_trajectory = os.path.join(directory, "node.tum")
    parameters_file, parameters = launch_parameters(env, directory)
    launch = processes.start("roslaunch", [
        "roslaunch", "dgmap", "slam_gmapping.launch", "trajectory_file:=" + node_trajectory])
    rospy.init_node("dgmap_node_test", anonymous=True, disable_signals=True)
    observer = Observer()
    # The bag's /tf_static is not latched: the node must listen before the bag starts.
    wait_for("the node to subscribe to /scan, /tf and /tf_static",
             lambda: launch.poll() is None and node_subscribed(master) or _died(launch), 60.0)
    assert launch.poll() is None, "roslaunch exited early, see " + launch.output_path

    play_started = time.monotonic()
    player = processes.start("rosbag_play", [
        "rosbag", "play", "--clock", "-q", "--wait-for-subscribers", "-d", "0.5",
        "-r", str(args.rate), "-u", str(args.duration), args.bag,
        "--topics", "/scan", "/tf", "/tf_static"])
    player.wait(timeout=args.duration / args.rate + 120.0)
    assert player.returncode == 0, "rosbag play failed, see " + player.output_path
    log("rosbag play: %.1f s of bag in %.1f s" % (args.duration,
                                                  time.monotonic() - play_started))
    # The node may still be working through queued scans; the map of the last snapshot
    # and the last broadcasts arrive shortly after.
    time.sleep(2.0)
    rospy.wait_for_service("/dynamic_map", timeout=10.0)
    dynamic_map = rospy.ServiceProxy("/dynamic_map", GetMap)()
    check_map(observer, dynamic_map)
    check_transform(observer, parameters.get("tf_delay", 0.05))
    with observer.lock:
        entropy = list(observer.entropy)
    log("~entropy: %d values, last %.3f" % (len(entropy), entropy[-1] if entropy else -1))
    assert entropy, "no ~entropy published"
    bound = math.log(parameters.get("particles", 30)) + 1e-9
    assert all(0.0 <= e <= bound for e in entropy), "entropy outside [0, log N]"

    Processes.stop(launch, grace=60.0)
    assert os.path.exists(node_trajectory), "the node wrote no trajectory, see " + \
        launch.output_path
    with open(launch.output_path) as f:
        node_log = f.read()
    received, added, processed, odometry_only, dropped = node_summary(node_log,
                                                                      launch.output_path)
    with observer.lock:
        log("~dropped_scans during the run: %s" % observer.dropped)
    assert odometry_only == 0, "the queue dropped scans"

    played = played_scan_stamps(args.bag, args.duration)
    node = read_tum(node_trajectory)
    log("bag window: %d scans played; the node added %d (%d processed), dropped %d"
        % (len(played), added, processed, dropped))
    assert received == len(played), "the node received %d of %d scans" % (received,
                                                                           len(played))
    assert len(node) == added and added + dropped == received, "drops not accounted for"
    assert dropped <= MAX_END_DROPS, "the node dropped %d scans" % dropped
    # The node's scans must be the first ones of the window: drops only at its end.
    for i, pose in enumerate(node):
        assert abs(pose[0] - played[i]) <= 1.5e-6, "pose %d is not scan %d" % (i, i)

    run_directory = os.path.join(directory, "run")
    run_started = time.monotonic()
    # The node has no log to match the scans between updates against the final map with
    # (matched_final_map): `dgmap run` without it computes what the node does.
    subprocess.run([args.dgmap, "run", args.bag, "--out", run_directory, "--odom-from-tf",
                    "--config", parameters_file, "--max-scans", str(len(node)), "--quiet",
                    "--set", "matched_final_map=false"],
                   env=env, check=True)
    log("dgmap run --max-scans %d: %.1f s" % (len(node), time.monotonic() - run_started))
    run = read_tum(os.path.join(run_directory, "trajectory.tum"))
    position, angle, index = compare_trajectories(node, run)
    log("node vs dgmap run over %d poses: max position difference %.3g m (pose %d), "
        "max angle difference %.3g rad" % (len(node), position, index, angle))
    assert position <= POSITION_TOLERANCE and angle <= ANGLE_TOLERANCE, \
        "trajectories differ beyond %g m / %g rad" % (POSITION_TOLERANCE, ANGLE_TOLERANCE)

    # A helper robot: `dgmap worker` under roslaunch (which appends __name:= and __log:=), on
    # CURVE links with its own key and a main robot's public key allowed.
    keys = os.path.join(directory, "keys")
    os.makedirs(os.path.join(keys, "mains"))
    for name in ("helper", "main"):
        subprocess.run([args.dgmap, "keygen", os.path.join(keys, name)], env=env, check=True,
                       stdout=subprocess.DEVNULL)
    shutil.copy(os.path.join(keys, "main.pub"), os.path.join(keys, "mains"))
    endpoint = "tcp://127.0.0.1:%d" % free_port()
    helper = processes.start("helper_robot", ["roslaunch", "dgmap", "helper_robot.launch",
                                              "endpoint:=" + endpoint,
                                              "secret_key:=" + os.path.join(keys, "helper.key"),
                                              "allow_keys:=" + os.path.join(keys, "mains")])
    wait_for("the helper to listen", lambda: "listening on " + endpoint in open(
        helper.output_path).read() or _died(helper), 60.0)
    assert helper.poll() is None, "helper_robot.launch failed, see " + helper.output_path
    Processes.stop(helper, grace=30.0)
    log("helper_robot.launch: a worker listened on %s and stopped on SIGINT (exit %s)"
        % (endpoint, helper.returncode))


class Skip(Exception):
    """The case cannot run on this machine (the reason is the message)."""


# The real-time case: a weak main robot (a CPU quota) that cannot keep up with the bag in real
# time alone, and the same robot with two helpers.
MAIN_QUOTA = 0.15    # cores of the main robot (roslaunch and dgmap_node)
HELPER_QUOTA = 0.8   # cores of each spawned helper (the two share one cgroup of 1.6 cores)
# The rate is chosen so that the classical node's scan matching needs this many times the time
# it has: it keeps a third of the updates; the Stateful node, with about four times the CPU,
# keeps up or nearly. Measured on this machine right before, so a faster matcher or a loaded
# machine changes the rate, not the outcome.
CLASSICAL_LOAD = 2.0
# Enough work per second of log that the rate stays moderate: at slam_gmapping's update distances
# the window holds 93 updates, and the rate would be ~40 x, where ROS's own traffic (tf, scans)
# takes much of a weak robot's CPU.
REALTIME_PARTICLES = 90
REALTIME_LINEAR_UPDATE = 1.0
REALTIME_ANGULAR_UPDATE = 0.5


def load_team_module():
    import importlib.machinery
    import importlib.util
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts", "team")
    loader = importlib.machinery.SourceFileLoader("dgteam", path)
    spec = importlib.util.spec_from_loader("dgteam", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def relations_error(dgmap, trajectory, relations, env):
    """(mean translational error in m, relations used) of a trajectory (dgmap eval)."""
    import json
    result = subprocess.run([dgmap, "eval", trajectory, relations, "--json"], env=env, check=True,
                            capture_output=True, text=True)
    evaluation = json.loads(result.stdout)
    return evaluation["trans_abs"]["mean"], evaluation["used"]


def realtime_case(args, env, directory, processes, master):
    """Classical and Stateful with two spawned helpers, each played the bag at a rate at which
    the classical node drops scans: the distributed node must drop fewer (on ~dropped_scans) and
    its trajectory's relations error must be lower."""
    import rospy
    team = load_team_module()
    if os.geteuid() != 0:
        raise Skip("needs root for the CPU cgroups of the emulated robots")
    try:
        controller = team.CpuController()
    except team.TeamError as error:
        raise Skip(str(error))
    relations = os.path.join(os.path.dirname(args.bag), "intel.relations")
    if not os.path.exists(relations):
        raise Skip("no relations file beside the bag: " + relations)
    tag = team.base36(os.getpid())
    cgroups = []
    try:
        main_cgroup = team.RobotCgroup(controller, "dgteam-%s-rosmain" % tag, MAIN_QUOTA, 10000,
                                       "normal")
        cgroups.append(main_cgroup)
        helpers_cgroup = team.RobotCgroup(controller, "dgteam-%s-roshelpers" % tag,
                                          2 * HELPER_QUOTA, 10000, "normal")
        cgroups.append(helpers_cgroup)
        # The spawned workers run this, which puts them into the helpers' cgroup.
        worker_program = os.path.join(directory, "helper_robot.sh")
        with open(worker_program, "w") as f:
            f.write("#!/bin/sh\n")
            for cgroup_directory in helpers_cgroup.directories:
                f.write('echo $$ > "%s" || exit 1\n' % os.path.join(str(cgroup_directory),
                                                                    "cgroup.procs"))
            f.write('exec "%s" "$@"\n' % os.path.abspath(args.dgmap))
        os.chmod(worker_program, 0o755)
        master.setParam("/slam_gmapping/worker_program", worker_program)

        # main_robot.launch with the case's update distances.
        launch_file = os.path.join(directory, "realtime.launch")
        arguments = ["mode", "local_workers", "spawn_workers", "particles", "trajectory_file"]
        with open(launch_file, "w") as f:
            f.write("<launch>\n")
            for name in arguments:
                f.write('  <arg name="%s" default=""/>\n' % name)
            f.write('  <include file="$(find dgmap)/launch/main_robot.launch">\n')
            for name in arguments:
                f.write('    <arg name="%s" value="$(arg %s)"/>\n' % (name, name))
            f.write('  </include>\n')
            f.write('  <param name="slam_gmapping/linearUpdate" value="%g"/>\n'
                    % REALTIME_LINEAR_UPDATE)
            f.write('  <param name="slam_gmapping/angularUpdate" value="%g"/>\n'
                    % REALTIME_ANGULAR_UPDATE)
            f.write("</launch>\n")

        # 1. How long the classical robot takes for the window's scans, offline.
        played = played_scan_stamps(args.bag, args.duration)
        particles = "particles:=%d" % REALTIME_PARTICLES
        classical_args = ["mode:=classical", "local_workers:=0", "spawn_workers:=0", particles]
        parameters_file, _ = launch_parameters(env, directory, launch_file, classical_args)
        calibration = os.path.join(directory, "calibration")
        subprocess.run(main_cgroup.join_command() + [
            args.dgmap, "run", args.bag, "--out", calibration, "--odom-from-tf", "--config",
            parameters_file, "--max-scans", str(len(played)), "--quiet",
            "--set", "matched_final_map=false"], env=env, check=True)  # as the node (no log)
        import json
        with open(os.path.join(calibration, "stats.json")) as f:
            offline = json.load(f)
        busy = offline["time"]["slam_seconds"]
        rate = round(min(80.0, max(2.0, CLASSICAL_LOAD * args.duration / busy)), 2)
        offline_error, _ = relations_error(args.dgmap, os.path.join(calibration, "trajectory.tum"),
                                           relations, env)
        log("offline on the main robot (%.2f cores): %d scans, %d processed in %.1f s of SLAM; "
            "error %.4f m; playing at %g x" % (MAIN_QUOTA, len(played),
                                              offline["scans_processed"], busy, offline_error,
                                              rate))

        rospy.init_node("dgmap_node_test", anonymous=True, disable_signals=True)
        observer = Observer()
        results = {}
        for label, launch_args in (
                ("classical", classical_args),
                ("stateful", ["mode:=stateful", "local_workers:=0", "spawn_workers:=2",
                              particles])):
            trajectory = os.path.join(directory, label + ".tum")
            with observer.lock:
                observer.dropped = None
            launch = processes.start("roslaunch_" + label, main_cgroup.join_command() + [
                "roslaunch", launch_file, "trajectory_file:=" + trajectory] + launch_args)
            wait_for("the %s node to subscribe" % label,
                     lambda: launch.poll() is None and node_subscribed(master) or _died(launch),
                     60.0)
            assert launch.poll() is None, "roslaunch exited early, see " + launch.output_path
            play_started = time.monotonic()
            player = processes.start("rosbag_play_" + label, [
                "rosbag", "play", "--clock", "-q", "--wait-for-subscribers", "-d", "0.5",
                "-r", str(rate), "-u", str(args.duration), args.bag,
                "--topics", "/scan", "/tf", "/tf_static"])
            player.wait(timeout=args.duration / rate + 120.0)
            assert player.returncode == 0, "rosbag play failed, see " + player.output_path
            played_seconds = time.monotonic() - play_started
            time.sleep(1.0)
            Processes.stop(launch, grace=60.0)
            wait_for("the %s node to go" % label, lambda: not node_subscribed(master), 30.0)
            with open(launch.output_path) as f:
                node_log = f.read()
            received, added, processed, odometry_only, dropped = node_summary(
                node_log, launch.output_path)
            with observer.lock:
                published = observer.dropped
            error, used = relations_error(args.dgmap, trajectory, relations, env)
            helper_cpu = helpers_cgroup.usage_seconds()
            results[label] = {"dropped": dropped, "published": published, "processed": processed,
                              "error": error}
            log("%s: played in %.1f s; %d scans received, %d processed, %d dropped (~dropped_scans "
                "%s), %d added as odometry only; relations error %.4f m over %d relations; "
                "helpers' CPU so far %.1f s" % (label, played_seconds, received, processed, dropped,
                                               published, odometry_only, error, used,
                                               helper_cpu or 0.0))
            assert received == len(played), "the node received %d of %d scans" % (received,
                                                                                   len(played))
            assert published == dropped, "~dropped_scans says %s, the log %d" % (published,
                                                                                 dropped)
        classical, stateful = results["classical"], results["stateful"]
        log("classical drops %d scans, error %.4f m; Stateful with two helpers drops %d, error "
            "%.4f m (offline, every scan: %.4f m)" % (classical["dropped"], classical["error"],
                                                      stateful["dropped"], stateful["error"],
                                                      offline_error))
        # The rate is chosen for it: a classical node that keeps up would make the case moot.
        assert classical["dropped"] > 0.3 * len(played), \
            "classical dropped only %d of %d scans at %g x" % (classical["dropped"], len(played), rate)
        assert stateful["dropped"] < classical["dropped"], "Stateful did not drop fewer scans"
        assert stateful["error"] < classical["error"], "Stateful's error is not lower"
        return True
    finally:
        for cgroup in reversed(cgroups):
            cgroup.remove()


def _master_up(master):
    try:
        master.getPid()
        return True
    except Exception:  # not up yet: connection refused
        return False


def _died(process):
    return process.poll() is not None


if __name__ == "__main__":
    sys.exit(main())
