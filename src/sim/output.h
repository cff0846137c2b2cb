#pragma once
// The files a simulated run leaves in its directory, named so that `dgmap run` and `dgmap eval`
// take them as they take a benchmark log: the log, its ground truth and its relations.

#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/relation.h"
#include "io/log.h"
#include "sim/simulator.h"
#include "sim/world.h"

namespace dgmap::sim {

inline constexpr std::string_view kLogFile = "log.clf";  // CARMEN log
inline constexpr std::string_view kBagFile = "log.bag";  // the same as a ROS 1 bag
inline constexpr std::string_view kGroundTruthFile = "ground_truth.tum";
inline constexpr std::string_view kRelationsFile = "relations";  // Kümmerle's format
inline constexpr std::string_view kPictureFile = "world.svg";
inline constexpr std::string_view kRecordFile = "sim.json";  // parameters and summary

// Writes every file above into `directory` (created if missing); the bag only when `with_bag`.
// `record` is stored as sim.json with a "files" and a "summary" section added. Throws
// std::runtime_error naming the file that could not be written; files written before stay.
void WriteSimulation(const std::filesystem::path& directory, const SimulationResult& result,
                     const World& world, nlohmann::json record, bool with_bag);

// "t1 t2 x y z roll pitch yaw" per relation, as the benchmark's relations files are.
void WriteRelations(const std::filesystem::path& path, std::span<const eval::Relation> relations);

// The world's outline with the ground-truth path over it, north up, 1 m = 20 px.
std::string WorldSvg(const World& world, std::span<const io::StampedPose> path,
                     std::string_view title);

// The log as a bag: /scan, /odom, /tf (odom → base_link) and /tf_static (base_link → laser).
void WriteBag(const std::filesystem::path& path, const io::Log& log);

}  // namespace dgmap::sim
