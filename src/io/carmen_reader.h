#pragma once
// Reads CARMEN text logs (.clf/.log, plain or gzip-compressed) into a Log.
//
// Message types read: FLASER and RLASER (front/rear laser with robot pose and odometry),
// ROBOTLASER1 and ROBOTLASER2 (laser with its own layout, laser pose and robot pose), RAWLASER1..4
// (laser with layout only; odometry is interpolated from ODOM lines), ODOM, and PARAM. Comment
// lines (#) and other message types are skipped and counted in the ReadReport. Malformed input
// throws InputError with "FILE:LINE: FIELD: problem (value 'x')".
//
// PARAM lines understood (others are counted as skipped; disable all with use_params = false):
//   robot_front_laser_max, robot_rear_laser_max          range_max in metres of FLASER / RLASER
//   robot_front_laser_fov, laser_front_laser_fov         field of view in degrees of FLASER lines
//   robot_rear_laser_fov, laser_rear_laser_fov           same for RLASER lines
//   robot_frontlaser_offset, robot_rearlaser_offset      laser x in the robot frame, metres
//   robot_frontlaser_side_offset, robot_rearlaser_side_offset   laser y, metres
// A PARAM line applies to the lines after it (CARMEN's logger writes them at the top).

#include <filesystem>
#include <optional>
#include <string>

#include "io/beam_layout.h"
#include "io/log.h"
#include "io/odometry_interpolation.h"
#include "io/read_report.h"

namespace dgmap::io {

struct CarmenOptions {
  // FLASER/RLASER lines carry no beam layout. Unset, their n beams are those of a 180° scanner
  // (HalfCircleLayout: odd n from −90° to +90° inclusive, even n centred at steps of π/n). A field
  // of view (here or from PARAM robot_front_laser_fov, which wins) spreads them evenly over it,
  // both ends included (increment fov / (n - 1)).
  std::optional<double> fov;        // radians
  std::optional<double> angle_min;  // radians; unset: centred
  // Replaces every laser line's layout, the one a PARAM or ROBOTLASER/RAWLASER line declares
  // included (`dgmap run --beam-layout`).
  std::optional<BeamLayoutOverride> layout;
  // CARMEN has no minimum range; FLASER/RLASER have no maximum (PARAM robot_*_laser_max overrides;
  // ROBOTLASER and RAWLASER lines carry their own).
  double range_min = 0.0;
  // 0: detect. The log's largest reading, when it occurs on at least 0.1 % of the beams (and 10
  // times), is taken as the scanner's "no return" value and becomes range_max, so those readings
  // are invalid (81.83 m in Intel's log, 50 m in ACES'); otherwise 80 m, a SICK LMS's range.
  double range_max = 0.0;
  // Take a scan's odometry from the ODOM lines, interpolated at the scan stamp, instead of the
  // odometry the FLASER/ROBOTLASER line carries.
  bool interpolate_odometry = false;
  // kPrevious: take it from the ODOM lines too, as the last one at or before the scan's stamp.
  OdometryAtScan odometry_at_scan = OdometryAtScan::kInterpolated;
  bool use_params = true;  // apply the log's PARAM lines
  // Which laser messages become frames: "FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2",
  // "RAWLASER1".."RAWLASER4". Empty: the first of FLASER, ROBOTLASER1, RAWLASER1 the log holds
  // (new CARMEN logs hold one laser twice, as ROBOTLASER1 and RAWLASER1).
  std::string laser_message;
};

// Frames are the selected laser lines in stamp order (stamp = ipc_timestamp), each with the
// line's odometry (or ODOM interpolated, see above); logged_poses are the lines' robot poses
// ("x y theta"), empty for RAWLASER; odometry is the ODOM stream.
Log ReadCarmenLog(const std::filesystem::path& path, const CarmenOptions& options = {},
                  ReadReport* report = nullptr);

}  // namespace dgmap::io
