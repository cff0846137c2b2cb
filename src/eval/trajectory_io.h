#pragma once
// Readers and writers of the files the evaluation consumes: trajectories (TUM or corrected CARMEN
// logs), relations files and CARMEN odometry. Every malformed line throws io::InputError
// "FILE:LINE: what".

#include <filesystem>
#include <span>
#include <vector>

#include "eval/relation.h"
#include "io/log.h"

namespace dgmap::eval {

// A TUM trajectory ("stamp x y z qx qy qz qw", yaw taken from the quaternion) or a corrected
// CARMEN log (the robot-pose slot "x y theta" of FLASER and ROBOTLASER1 lines, stamped with their
// ipc_timestamp). The format is told by the first data line: a number starts TUM, a message name
// starts CARMEN. Plain or gzip. Poses in file order; empty when the file holds none.
std::vector<io::StampedPose> ReadTrajectory(const std::filesystem::path& path);

// A relations file: "t1 t2 x y z roll pitch yaw" per line, '#' comments. z, roll and pitch are
// read but not kept: the benchmark is planar.
std::vector<Relation> ReadRelations(const std::filesystem::path& path);

// The odometry of a CARMEN log (plain or gzip): its ODOM lines; in a log without ODOM lines the
// odometry slot of FLASER lines, else the robot pose of ROBOTLASER1 lines. In stamp order. Throws
// io::InputError when the log holds no odometry at all.
std::vector<io::OdometrySample> ReadOdometry(const std::filesystem::path& path);

// Writes "stamp x y 0 0 0 qz qw" lines (stamp %.6f, metres %.6f, quaternion %.9f) that
// ReadTrajectory and the TUM tools read. Throws std::runtime_error when the file cannot be written.
void WriteTum(const std::filesystem::path& path, std::span<const io::StampedPose> trajectory);

}  // namespace dgmap::eval
