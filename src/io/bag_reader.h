#pragma once
// Reads ROS 1 bags (sensor_msgs/LaserScan + nav_msgs/Odometry or /tf) into a Log, with Debian's
// rosbag_storage (bz2 and lz4 chunks included). Built only when the ROS packages are found;
// otherwise ReadBag throws InputError "built without ROS bag support".

#include <filesystem>
#include <optional>
#include <string>

#include "io/beam_layout.h"
#include "io/log.h"
#include "io/odometry_interpolation.h"
#include "io/read_report.h"

namespace dgmap::io {

struct BagOptions {
  std::string scan_topic = "/scan";
  std::string odom_topic = "/odom";
  // Odometry from /tf (the odom_frame → base_frame transform) instead of odom_topic. /tf is also
  // used when the bag has no odom_topic.
  bool use_tf = false;
  std::string base_frame = "base_link";
  std::string odom_frame = "odom";
  OdometryAtScan odometry_at_scan = OdometryAtScan::kInterpolated;
  // Replaces the layout (angle_min, angle_increment) every LaserScan declares: bags converted from
  // CARMEN logs carry their converter's guess. Unset, a scan whose layout no scanner gives (an even
  // number of beams over exactly 180°, IsConvertersHalfCircleGuess) gets the FLASER rule
  // (HalfCircleLayout) and the report a warning; Kind::kRecorded keeps every declared layout.
  std::optional<BeamLayoutOverride> layout;
};

// Frames: every scan on scan_topic, stamped with its header stamp rounded to microseconds, in stamp
// order, with the odometry linearly interpolated at that stamp, or the last sample at or before it
// (odometry_at_scan); the nearest sample before the first or after the last one, counted in
// ReadReport::odometry_clamped. The laser mount is the base_frame →
// scan frame transform from /tf_static (or, failing that, the first one on /tf), projected onto the
// plane; a laser rolled by π is mirrored (MirrorUpsideDown). No transform for the laser frame: the
// laser sits at the base origin (noted in the report). Odometry: the odom stream, also µs-rounded.
// Throws InputError naming the file for an unreadable or truncated bag, a missing topic, or a topic
// of the wrong type.
Log ReadBag(const std::filesystem::path& path, const BagOptions& options = {},
            ReadReport* report = nullptr);

// Whether this build can read bags.
bool HasBagSupport();

}  // namespace dgmap::io
