#pragma once
// Parameters by slam_gmapping's names, mapped onto the options structs of each component. The CLI,
// the YAML files and the ROS node all go through SetParameter, so names and defaults exist once.

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "filter/particle_filter.h"

namespace dgmap::config {

// slam_gmapping's node parameters: used by the ROS node, accepted (and ignored, but for
// scan_queue_size with --realtime) by `dgmap run` so that one YAML file serves both.
struct NodeOptions {
  std::string base_frame = "base_link";
  std::string map_frame = "map";
  std::string odom_frame = "odom";
  double map_update_interval = 5.0;       // seconds between map publications
  int throttle_scans = 1;                 // process every n-th scan
  double occ_thresh = 0.25;               // cells above are occupied in the published map
  double transform_publish_period = 0.05; // seconds between map → odom broadcasts (0: off)
  double tf_delay = 0.05;                 // future-dating of map → odom (slam_gmapping: the period)
  // Ours: scans that wait for a busy filter before the oldest is dropped (the node, and
  // `dgmap run --realtime`).
  int scan_queue_size = 100;
  // Ours: keep every LaserScan's declared angles, even an even number of beams over exactly 180°,
  // which no scanner reads and which the node and the bag reader otherwise lay out as a converted
  // CARMEN log's (io::IsConvertersHalfCircleGuess; `dgmap run --beam-layout recorded`).
  bool keep_scan_angles = false;
};

// Where the per-particle work runs (our parameters; see the README).
enum class Mode { kClassical, kThreads, kStateless, kStateful };
std::string_view ModeName(Mode mode);  // "classical", … as the parameter takes it

struct DistributedOptions {
  // By default one matching thread per core (threads with local_workers 0); classical is the
  // single-thread reference. Every mode gives the same bits.
  Mode mode = Mode::kThreads;
  std::vector<std::string> workers;  // ZeroMQ endpoints of remote workers
  int local_workers = 0;  // threads of the main robot that match too (threads: 0 = one per core)
  std::vector<int> split;  // stateful: particles per worker ("10,10,10"); empty: "auto"
  // A live worker sent nothing this long is pinged, so that it keeps this run's session and
  // maps while no scans come (its `--session-idle-s` must be longer); 0: never.
  int heartbeat_ms = 1000;
};

// How the links to workers are secured (docs/SECURITY.md): a CURVE key pair, or plaintext.
// Neither, with workers to talk to, is refused when the back end is made.
struct SecurityParameters {
  std::string secret_key;  // this robot's NAME.key from `dgmap keygen NAME`
  bool insecure = false;   // plaintext without authentication (a trusted network only)
};

struct Parameters {
  filter::SlamOptions slam;
  NodeOptions node;
  DistributedOptions distributed;
  SecurityParameters security;
};

class ParameterError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Sets one parameter from its text form; `origin` names where it came from (file:line, --flag).
// Throws ParameterError for an unknown name or a value of the wrong kind or range.
void SetParameter(Parameters& parameters, std::string_view name, const std::string& value,
                  std::string_view origin);

std::vector<std::string> ParameterNames();

// Applies every key of a flat YAML map; an unknown key is an error naming file and line.
void ApplyYamlFile(Parameters& parameters, const std::filesystem::path& path);

nlohmann::json ToJson(const Parameters& parameters);

}  // namespace dgmap::config
