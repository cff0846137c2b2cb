#pragma once
// Writes logs as CARMEN text logs that ReadCarmenLog (and the Freiburg tools) read back.
//
// Layout: PARAM lines describing the laser, then ODOM lines (from log.odometry) and one laser line
// per frame, interleaved by stamp. If every frame has a FLASER layout (beams spread evenly and
// symmetrically, endpoints inclusive, one field of view and one range_max for the whole log, laser
// at the robot origin), the laser lines are FLASER and PARAM robot_front_laser_max (and
// robot_front_laser_fov unless the reader's layout without one, HalfCircleLayout, gives it) carry
// range_max and the field of view; otherwise all are ROBOTLASER1, which carries layout, range_max
// and mount per line. Lines are never mixed, because a reader takes one laser message type.
//
// Numbers: poses and stamps with 6 decimals (CARMEN's own precision); ranges and beam angles in the
// shortest decimal form that reads back to the same float/double, so a round trip is lossless
// ("1.07" for the float nearest 1.07). A range of +inf is written as range_max (no return), NaN
// and -inf as 0 (invalid); CARMEN has no words for them. range_min is not written: CARMEN has no
// field for it, the reader takes CarmenOptions::range_min.
//
// All writers write a temporary file and rename it (see AtomicFile), gzip-compress when the path
// ends in ".gz", and throw std::runtime_error naming the path on failure.

#include <filesystem>
#include <span>

#include "io/log.h"

namespace dgmap::io {

// The pose slot ("x y theta" of FLASER) holds log.logged_poses when the log has them, else each
// frame's odometry; the odometry slot holds the odometry. ROBOTLASER1 lines have a single (robot)
// pose, which CARMEN defines as odometry, so they hold the odometry.
void WriteCarmenLog(const std::filesystem::path& path, const Log& log);

// As WriteCarmenLog, with the corrected robot poses in the pose slot ("x y theta" of FLASER, robot
// pose of ROBOTLASER1), where Freiburg's metricEvaluator reads them. Each corrected pose belongs to
// the frame with the same stamp (to 1 µs); frames without a corrected pose are left out. Throws
// std::invalid_argument if a corrected pose matches no frame.
void WriteCorrectedCarmenLog(const std::filesystem::path& path, const Log& log,
                             std::span<const StampedPose> corrected);

}  // namespace dgmap::io
