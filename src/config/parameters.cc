#include "config/parameters.h"

#include <yaml-cpp/yaml.h>

#include <charconv>
#include <functional>
#include <sstream>

namespace dgmap::config {
namespace {

struct Entry {
  std::string name;
  std::function<void(Parameters&, const std::string& value, std::string_view origin)> set;
  std::function<nlohmann::json(const Parameters&)> get;
};

[[noreturn]] void BadValue(std::string_view origin, std::string_view name, const std::string& value,
                           std::string_view expected) {
  std::ostringstream message;
  message << origin << ": parameter '" << name << "': expected " << expected << ", got '" << value << "'";
  throw ParameterError(message.str());
}

double ParseDouble(std::string_view origin, std::string_view name, const std::string& value) {
  double parsed = 0.0;
  const auto [end, error] = std::from_chars(value.data(), value.data() + value.size(), parsed);
  if (error != std::errc() || end != value.data() + value.size()) BadValue(origin, name, value, "a number");
  return parsed;
}

long long ParseInteger(std::string_view origin, std::string_view name, const std::string& value) {
  long long parsed = 0;
  const auto [end, error] = std::from_chars(value.data(), value.data() + value.size(), parsed);
  if (error != std::errc() || end != value.data() + value.size()) BadValue(origin, name, value, "an integer");
  return parsed;
}

bool ParseBool(std::string_view origin, std::string_view name, const std::string& value) {
  if (value == "true" || value == "True" || value == "1") return true;
  if (value == "false" || value == "False" || value == "0") return false;
  return BadValue(origin, name, value, "true or false"), false;
}



Entry Real(std::string name, double& (*field)(Parameters&), double min = -1e300) {
  return {name,
          [field, name, min](Parameters& p, const std::string& value, std::string_view origin) {
            const double parsed = ParseDouble(origin, name, value);
            if (!(parsed >= min)) BadValue(origin, name, value, "a number ≥ " + std::to_string(min));
            field(p) = parsed;
          },
          [field](const Parameters& p) { return nlohmann::json(field(const_cast<Parameters&>(p))); }};
}

Entry Integer(std::string name, int& (*field)(Parameters&), long long min, long long max) {
  return {name,
          [field, name, min, max](Parameters& p, const std::string& value, std::string_view origin) {
            const long long parsed = ParseInteger(origin, name, value);
            if (parsed < min || parsed > max)
              BadValue(origin, name, value, "an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
            field(p) = static_cast<int>(parsed);
          },
          [field](const Parameters& p) { return nlohmann::json(field(const_cast<Parameters&>(p))); }};
}

Entry Text(std::string name, std::string& (*field)(Parameters&)) {
  return {name, [field](Parameters& p, const std::string& value, std::string_view) { field(p) = value; },
          [field](const Parameters& p) { return nlohmann::json(field(const_cast<Parameters&>(p))); }};
}

Entry Flag(std::string name, bool& (*field)(Parameters&)) {
  return {name,
          [field, name](Parameters& p, const std::string& value, std::string_view origin) {
            field(p) = ParseBool(origin, name, value);
          },
          [field](const Parameters& p) { return nlohmann::json(field(const_cast<Parameters&>(p))); }};
}

std::vector<std::string> SplitList(const std::string& value) {
  std::vector<std::string> items;
  std::string item;
  std::istringstream stream(value);
  while (std::getline(stream, item, ',')) {
    const auto first = item.find_first_not_of(" \t[]'\"");
    const auto last = item.find_last_not_of(" \t[]'\"");
    if (first != std::string::npos) items.push_back(item.substr(first, last - first + 1));
  }
  return items;
}

const std::vector<Entry>& Entries() {
  static const std::vector<Entry> entries = {
      // The filter.
      Integer("particles", [](Parameters& p) -> int& { return p.slam.filter.particles; }, 1, 100000),
      Real("linearUpdate", [](Parameters& p) -> double& { return p.slam.filter.linearUpdate; }, 0.0),
      Real("angularUpdate", [](Parameters& p) -> double& { return p.slam.filter.angularUpdate; }, 0.0),
      Real("temporalUpdate", [](Parameters& p) -> double& { return p.slam.filter.temporalUpdate; }),
      Real("resampleThreshold", [](Parameters& p) -> double& { return p.slam.filter.resampleThreshold; }, 0.0),
      Real("ogain", [](Parameters& p) -> double& { return p.slam.filter.ogain; }, 1e-9),
      {"seed",
       [](Parameters& p, const std::string& value, std::string_view origin) {
         const long long seed = ParseInteger(origin, "seed", value);
         if (seed < 0) BadValue(origin, "seed", value, "a non-negative integer");
         p.slam.filter.seed = static_cast<std::uint64_t>(seed);
       },
       [](const Parameters& p) { return nlohmann::json(p.slam.filter.seed); }},
      // The motion model.
      Real("srr", [](Parameters& p) -> double& { return p.slam.motion.srr; }, 0.0),
      Real("srt", [](Parameters& p) -> double& { return p.slam.motion.srt; }, 0.0),
      Real("str", [](Parameters& p) -> double& { return p.slam.motion.str; }, 0.0),
      Real("stt", [](Parameters& p) -> double& { return p.slam.motion.stt; }, 0.0),
      // The scan matcher.
      Real("maxRange", [](Parameters& p) -> double& { return p.slam.matcher.maxRange; }, 0.0),
      Real("maxUrange", [](Parameters& p) -> double& { return p.slam.matcher.maxUrange; }, 0.0),
      Real("sigma", [](Parameters& p) -> double& { return p.slam.matcher.sigma; }, 1e-9),
      Integer("kernelSize", [](Parameters& p) -> int& { return p.slam.matcher.kernelSize; }, 0, 10),
      Real("lstep", [](Parameters& p) -> double& { return p.slam.matcher.lstep; }, 1e-9),
      Real("astep", [](Parameters& p) -> double& { return p.slam.matcher.astep; }, 1e-9),
      Integer("iterations", [](Parameters& p) -> int& { return p.slam.matcher.iterations; }, 0, 100),
      Real("lsigma", [](Parameters& p) -> double& { return p.slam.matcher.lsigma; }, 1e-9),
      Integer("lskip", [](Parameters& p) -> int& { return p.slam.matcher.lskip; }, 0, 1000),
      Real("minimumScore", [](Parameters& p) -> double& { return p.slam.matcher.minimumScore; }),
      Flag("freeCellCheck", [](Parameters& p) -> bool& { return p.slam.matcher.freeCellCheck; }),
      Flag("improved_proposal", [](Parameters& p) -> bool& { return p.slam.matcher.improved_proposal; }),
      Flag("laser_odometry", [](Parameters& p) -> bool& { return p.slam.laser_odometry.enabled; }),
      Flag("odometry_heading_check", [](Parameters& p) -> bool& { return p.slam.laser_odometry.check; }),
      Real("odometry_heading_check_distance",
           [](Parameters& p) -> double& { return p.slam.laser_odometry.check_distance; }, 1e-3),
      Real("odometry_heading_check_sigmas",
           [](Parameters& p) -> double& { return p.slam.laser_odometry.check_sigmas; }, 0.0),
      Real("llsamplerange", [](Parameters& p) -> double& { return p.slam.matcher.llsamplerange; }, 0.0),
      Real("llsamplestep", [](Parameters& p) -> double& { return p.slam.matcher.llsamplestep; }, 1e-9),
      Real("lasamplerange", [](Parameters& p) -> double& { return p.slam.matcher.lasamplerange; }, 0.0),
      Real("lasamplestep", [](Parameters& p) -> double& { return p.slam.matcher.lasamplestep; }, 1e-9),
      // The map.
      Real("delta", [](Parameters& p) -> double& { return p.slam.grid.delta; }, 1e-4),
      Real("xmin", [](Parameters& p) -> double& { return p.slam.grid.xmin; }),
      Real("ymin", [](Parameters& p) -> double& { return p.slam.grid.ymin; }),
      Real("xmax", [](Parameters& p) -> double& { return p.slam.grid.xmax; }),
      Real("ymax", [](Parameters& p) -> double& { return p.slam.grid.ymax; }),
      // slam_gmapping's node.
      Text("base_frame", [](Parameters& p) -> std::string& { return p.node.base_frame; }),
      Text("map_frame", [](Parameters& p) -> std::string& { return p.node.map_frame; }),
      Text("odom_frame", [](Parameters& p) -> std::string& { return p.node.odom_frame; }),
      Real("map_update_interval", [](Parameters& p) -> double& { return p.node.map_update_interval; }, 0.0),
      Integer("throttle_scans", [](Parameters& p) -> int& { return p.node.throttle_scans; }, 1, 1000000),
      Real("occ_thresh", [](Parameters& p) -> double& { return p.node.occ_thresh; }, 0.0),
      Real("transform_publish_period", [](Parameters& p) -> double& { return p.node.transform_publish_period; }, 0.0),
      Real("tf_delay", [](Parameters& p) -> double& { return p.node.tf_delay; }, 0.0),
      Integer("scan_queue_size", [](Parameters& p) -> int& { return p.node.scan_queue_size; }, 1, 1000000),
      Flag("keep_scan_angles", [](Parameters& p) -> bool& { return p.node.keep_scan_angles; }),
      // Distribution (ours).
      {"mode",
       [](Parameters& p, const std::string& value, std::string_view origin) {
         for (Mode mode : {Mode::kClassical, Mode::kThreads, Mode::kStateless, Mode::kStateful})
           if (value == ModeName(mode)) return void(p.distributed.mode = mode);
         BadValue(origin, "mode", value, "classical, threads, stateless or stateful");
       },
       [](const Parameters& p) { return nlohmann::json(ModeName(p.distributed.mode)); }},
      {"workers",
       [](Parameters& p, const std::string& value, std::string_view) { p.distributed.workers = SplitList(value); },
       [](const Parameters& p) { return nlohmann::json(p.distributed.workers); }},
      Integer("local_workers", [](Parameters& p) -> int& { return p.distributed.local_workers; }, 0, 1024),
      Integer("heartbeat_ms", [](Parameters& p) -> int& { return p.distributed.heartbeat_ms; }, 0, 60000),
      {"split",
       [](Parameters& p, const std::string& value, std::string_view origin) {
         std::vector<int> counts;
         if (value != "auto")
           for (const std::string& item : SplitList(value)) {
             const long long count = ParseInteger(origin, "split", item);
             if (count < 0 || count > 100000) BadValue(origin, "split", value, "auto or counts per worker");
             counts.push_back(static_cast<int>(count));
           }
         if (value != "auto" && counts.empty()) BadValue(origin, "split", value, "auto or counts per worker");
         p.distributed.split = counts;
       },
       [](const Parameters& p) {
         std::string text;
         for (int count : p.distributed.split) {
           if (!text.empty()) text += ',';
           text += std::to_string(count);
         }
         return nlohmann::json(text.empty() ? "auto" : text);
       }},
      // The trajectory output (ours).
      {"trajectory_between_updates",
       [](Parameters& p, const std::string& value, std::string_view origin) {
         using filter::BetweenUpdates;
         if (value == "odometry") p.slam.trajectory.between_updates = BetweenUpdates::kOdometry;
         else if (value == "interpolated") p.slam.trajectory.between_updates = BetweenUpdates::kInterpolated;
         else if (value == "matched") p.slam.trajectory.between_updates = BetweenUpdates::kMatched;
         else BadValue(origin, "trajectory_between_updates", value, "odometry, interpolated or matched");
       },
       [](const Parameters& p) {
         switch (p.slam.trajectory.between_updates) {
           case filter::BetweenUpdates::kInterpolated: return nlohmann::json("interpolated");
           case filter::BetweenUpdates::kMatched: return nlohmann::json("matched");
           case filter::BetweenUpdates::kOdometry: break;
         }
         return nlohmann::json("odometry");
       }},
      Real("matched_odometry_noise", [](Parameters& p) -> double& { return p.slam.trajectory.matched_odometry_noise; }, 1e-3),
      Flag("matched_final_map", [](Parameters& p) -> bool& { return p.slam.trajectory.matched_final_map; }),
      Flag("matched_timing_noise", [](Parameters& p) -> bool& { return p.slam.trajectory.matched_timing_noise; }),
      // The links' security (ours).
      Text("secret_key", [](Parameters& p) -> std::string& { return p.security.secret_key; }),
      Flag("insecure", [](Parameters& p) -> bool& { return p.security.insecure; }),
  };
  return entries;
}

}  // namespace

std::string_view ModeName(Mode mode) {
  switch (mode) {
    case Mode::kThreads: return "threads";
    case Mode::kStateless: return "stateless";
    case Mode::kStateful: return "stateful";
    case Mode::kClassical: break;
  }
  return "classical";
}

void SetParameter(Parameters& parameters, std::string_view name, const std::string& value, std::string_view origin) {
  for (const Entry& entry : Entries()) {
    if (entry.name == name) {
      entry.set(parameters, value, origin);
      return;
    }
  }
  std::ostringstream message;
  message << origin << ": unknown parameter '" << name << "'";
  throw ParameterError(message.str());
}

std::vector<std::string> ParameterNames() {
  std::vector<std::string> names;
  for (const Entry& entry : Entries()) names.push_back(entry.name);
  return names;
}

void ApplyYamlFile(Parameters& parameters, const std::filesystem::path& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path.string());
  } catch (const YAML::BadFile&) {
    throw ParameterError(path.string() + ": cannot read the file");
  } catch (const YAML::Exception& error) {
    throw ParameterError(path.string() + ":" + std::to_string(error.mark.line + 1) + ": " + error.msg);
  }
  if (root.IsNull()) return;  // an empty file sets nothing
  if (!root.IsMap()) throw ParameterError(path.string() + ": expected a map of parameter: value");
  for (const auto& item : root) {
    const std::string origin = path.string() + ":" + std::to_string(item.first.Mark().line + 1);
    const std::string name = item.first.as<std::string>();
    std::string value;
    if (item.second.IsScalar()) {
      value = item.second.as<std::string>();
    } else if (item.second.IsSequence()) {
      for (const auto& element : item.second) {
        if (!value.empty()) value += ',';
        value += element.as<std::string>();
      }
    } else {
      throw ParameterError(origin + ": parameter '" + name + "': expected a value or a list");
    }
    SetParameter(parameters, name, value, origin);
  }
}

nlohmann::json ToJson(const Parameters& parameters) {
  nlohmann::json json = nlohmann::json::object();
  for (const Entry& entry : Entries()) json[entry.name] = entry.get(parameters);
  return json;
}

}  // namespace dgmap::config
