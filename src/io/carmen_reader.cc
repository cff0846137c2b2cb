#include "io/carmen_reader.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <numbers>
#include <span>
#include <sstream>
#include <string_view>
#include <system_error>
#include <vector>

#include "io/line_reader.h"
#include "io/odometry_interpolation.h"

namespace dgmap::io {
namespace {

using geometry::LaserScan;
using geometry::Pose2;

enum class LaserFormat {
  kFlaser,      // FLASER/RLASER: n ranges, robot pose, odometry; no layout
  kRobotLaser,  // ROBOTLASERn: layout, ranges, remissions, laser pose, robot pose
  kRawLaser,    // RAWLASERn: layout, ranges, remissions; no pose
};
enum class LaserSide { kFront, kRear, kOther };

struct LaserKind {
  std::string_view name;
  LaserFormat format;
  LaserSide side;
};

constexpr std::array<LaserKind, 8> kLaserKinds = {{
    {"FLASER", LaserFormat::kFlaser, LaserSide::kFront},
    {"RLASER", LaserFormat::kFlaser, LaserSide::kRear},
    {"ROBOTLASER1", LaserFormat::kRobotLaser, LaserSide::kFront},
    {"ROBOTLASER2", LaserFormat::kRobotLaser, LaserSide::kRear},
    {"RAWLASER1", LaserFormat::kRawLaser, LaserSide::kFront},
    {"RAWLASER2", LaserFormat::kRawLaser, LaserSide::kRear},
    {"RAWLASER3", LaserFormat::kRawLaser, LaserSide::kOther},
    {"RAWLASER4", LaserFormat::kRawLaser, LaserSide::kOther},
}};
constexpr std::array<std::string_view, 3> kDefaultLaserPreference = {"FLASER", "ROBOTLASER1",
                                                                     "RAWLASER1"};

// Fields after the ranges (and remissions): FLASER "x y theta odom_x odom_y odom_theta ipc host
// logger", ROBOTLASER "laser_x .. turn_axis ipc host logger", RAWLASER "ipc host logger".
constexpr std::size_t kFlaserTrailingFields = 9;
constexpr std::size_t kRobotLaserTrailingFields = 14;
constexpr std::size_t kRawLaserTrailingFields = 3;
constexpr std::size_t kOdomFields = 10;  // including the message name

// One laser's settings as far as the PARAM lines read so far tell them.
struct LaserSettings {
  std::optional<double> fov;  // unset: HalfCircleLayout
  std::optional<double> angle_min;
  double range_max = 0.0;
  Pose2 mount;
};

struct ParsedScan {
  LaserScan scan;
  std::optional<Pose2> robot_pose;  // the line's robot pose ("x y theta")
  std::optional<Pose2> odometry;    // the line's odometry
};

std::string Quoted(std::string_view value) {
  constexpr std::size_t kMaxShown = 40;
  if (value.size() <= kMaxShown) return "'" + std::string(value) + "'";
  return "'" + std::string(value.substr(0, kMaxShown)) + "...'";
}

// Names a field in error messages ("FLASER range 57"); the text is only built on failure, because
// a log has millions of fields.
struct FieldName {
  std::string_view message;   // "FLASER"
  std::string_view name;      // "range"
  std::ptrdiff_t index = -1;  // the beam, for per-beam fields

  std::string str() const {
    std::string text = std::string(message) + " " + std::string(name);
    if (index >= 0) text += " " + std::to_string(index);
    return text;
  }
};

// The whitespace-separated fields of one line, with typed access that names file, line and field
// in its errors.
class LineFields {
 public:
  LineFields(const std::string& path, std::size_t line, std::string_view text)
      : path_(path), line_(line) {
    std::size_t i = 0;
    while (true) {
      i = text.find_first_not_of(" \t\r\f\v", i);
      if (i == std::string_view::npos) break;
      const std::size_t end = std::min(text.find_first_of(" \t\r\f\v", i), text.size());
      fields_.push_back(text.substr(i, end - i));
      i = end;
    }
  }

  std::size_t size() const { return fields_.size(); }
  bool empty() const { return fields_.empty(); }
  std::string_view operator[](std::size_t i) const { return fields_[i]; }

  [[noreturn]] void Fail(const FieldName& field, std::string_view problem,
                         std::string_view value) const {
    throw InputError(Where() + field.str() + ": " + std::string(problem) + " (value " +
                     Quoted(value) + ")");
  }

  std::string_view Text(std::size_t i, const FieldName& field) const {
    if (i >= fields_.size()) {
      throw InputError(Where() + field.str() + ": missing (the line has only " +
                       std::to_string(fields_.size()) + " fields; truncated line?)");
    }
    return fields_[i];
  }

  template <typename Number>
  Number Parse(std::size_t i, const FieldName& field) const {
    std::string_view text = Text(i, field);
    // from_chars rejects a leading '+', which printf("%+f") style writers emit.
    if (text.size() > 1 && text[0] == '+' && text[1] != '-') text.remove_prefix(1);
    Number value{};
    const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (error == std::errc::result_out_of_range) Fail(field, "number out of range", fields_[i]);
    if (error != std::errc() || end != text.data() + text.size()) {
      Fail(field, "not a number", fields_[i]);
    }
    return value;
  }

  double Finite(std::size_t i, const FieldName& field) const {
    const double value = Parse<double>(i, field);
    if (!std::isfinite(value)) Fail(field, "not a finite number", fields_[i]);
    return value;
  }

  // A count of following fields; checked against the fields the line actually has.
  std::size_t Count(std::size_t i, const FieldName& field) const {
    const long long value = Parse<long long>(i, field);
    if (value < 0) Fail(field, "negative count", fields_[i]);
    if (static_cast<unsigned long long>(value) > fields_.size()) {
      Fail(field, "count exceeds the " + std::to_string(fields_.size()) + " fields the line has",
           fields_[i]);
    }
    return static_cast<std::size_t>(value);
  }

  Pose2 ParsePose(std::size_t i, std::string_view message, std::string_view x_name,
                  std::string_view y_name, std::string_view theta_name) const {
    return {Finite(i, {message, x_name}), Finite(i + 1, {message, y_name}),
            Finite(i + 2, {message, theta_name})};
  }

  // Throws unless the line has exactly `expected` fields, which the count in field
  // `count_index` implies (count_index 0: a fixed-size message).
  void ExpectSize(std::size_t expected, const FieldName& count_field,
                  std::size_t count_index) const {
    if (fields_.size() == expected) return;
    if (count_index == 0) {
      throw InputError(Where() + std::string(count_field.message) + ": expected " +
                       std::to_string(expected) + " fields, found " +
                       std::to_string(fields_.size()) +
                       (fields_.size() < expected ? " (truncated line?)" : ""));
    }
    Fail(count_field,
         "the line's field count does not fit this count: expected " + std::to_string(expected) +
             " fields in all, found " + std::to_string(fields_.size()),
         fields_[count_index]);
  }

 private:
  std::string Where() const { return path_ + ":" + std::to_string(line_) + ": "; }

  const std::string& path_;
  std::size_t line_;
  std::vector<std::string_view> fields_;
};

class CarmenParser {
 public:
  CarmenParser(const std::string& path, const CarmenOptions& options, ReadReport& report)
      : path_(path), options_(options), report_(report) {
    front_.fov = rear_.fov = options.fov;
    front_.angle_min = rear_.angle_min = options.angle_min;
    front_.range_max = rear_.range_max = options.range_max;
    rear_.mount.theta = std::numbers::pi;  // CARMEN's rear laser looks backwards
  }

  void ParseLine(std::size_t line_number, std::string_view text) {
    const LineFields fields(path_, line_number, text);
    if (fields.empty()) return;
    const std::string_view message = fields[0];
    if (message.front() == '#') {
      ++report_.comment_lines;
      return;
    }
    if (message == "ODOM") return ParseOdom(fields);
    if (message == "PARAM") return ParseParam(fields, line_number);
    for (std::size_t kind = 0; kind < kLaserKinds.size(); ++kind) {
      if (message == kLaserKinds[kind].name) {
        scans_[kind].push_back(ParseLaser(fields, kLaserKinds[kind]));
        return;
      }
    }
    ++report_.skipped[std::string(message)];
  }

  Log Finish(std::size_t line_count) {
    Log log;
    log.source = path_;
    if (line_count == 0) throw InputError(path_ + ": empty file");
    report_.reordered += SortByStamp(odometry_, [](const OdometrySample& s) { return s.stamp; });
    log.odometry = std::move(odometry_);

    const std::size_t kind = SelectLaser(line_count);
    for (std::size_t other = 0; other < kLaserKinds.size(); ++other) {
      if (other != kind && !scans_[other].empty()) {
        report_.skipped[std::string(kLaserKinds[other].name) + " (not selected)"] +=
            scans_[other].size();
      }
    }
    std::vector<ParsedScan>& scans = scans_[kind];
    report_.reordered += SortByStamp(scans, [](const ParsedScan& s) { return s.scan.stamp; });

    const bool previous = options_.odometry_at_scan == OdometryAtScan::kPrevious;
    const bool from_odom_lines = options_.interpolate_odometry || previous ||
                                 kLaserKinds[kind].format == LaserFormat::kRawLaser;
    if (from_odom_lines && log.odometry.empty()) {
      throw InputError(path_ + ": " + std::string(kLaserKinds[kind].name) +
                       " scans need odometry from ODOM lines " +
                       (options_.interpolate_odometry ? "(interpolate_odometry is set)"
                        : previous                    ? "(odometry at scan: previous)"
                                                      : "(RAWLASER lines carry no pose)") +
                       ", but the log has no ODOM lines");
    }
    log.frames.reserve(scans.size());
    for (ParsedScan& parsed : scans) {
      geometry::SensorFrame frame;
      if (from_odom_lines) {
        const InterpolatedOdometry odometry =
            OdometryAt(log.odometry, parsed.scan.stamp, options_.odometry_at_scan);
        frame.odometry = odometry.pose;
        if (odometry.clamped) ++report_.odometry_clamped;
      } else {
        frame.odometry = *parsed.odometry;
      }
      if (parsed.robot_pose) log.logged_poses.push_back(*parsed.robot_pose);
      frame.scan = std::move(parsed.scan);
      log.frames.push_back(std::move(frame));
    }
    DetectNoReturnValue(log);
    return log;
  }

 private:
  // FLASER/RLASER frames whose range_max no option or PARAM line gave (0) get the detected "no
  // return" value (see CarmenOptions::range_max).
  void DetectNoReturnValue(Log& log) {
    constexpr double kDefaultRangeMax = 80.0;
    float largest = 0.0f;
    std::size_t largest_count = 0, beams = 0, frames = 0;
    for (const geometry::SensorFrame& frame : log.frames) {
      if (frame.scan.range_max > 0.0) continue;
      ++frames;
      for (const float r : frame.scan.ranges) {
        if (!std::isfinite(r)) continue;
        ++beams;
        if (r > largest) {
          largest = r;
          largest_count = 1;
        } else if (r == largest) {
          ++largest_count;
        }
      }
    }
    if (frames == 0) return;
    const bool saturated = largest_count >= 10 && largest_count * 1000 >= beams;
    const double range_max = saturated ? static_cast<double>(largest) : kDefaultRangeMax;
    for (geometry::SensorFrame& frame : log.frames) {
      if (frame.scan.range_max <= 0.0) frame.scan.range_max = range_max;
    }
    std::ostringstream note;
    if (saturated) {
      note << "range_max " << largest << " m: the log's largest reading, on " << largest_count << " of "
           << beams << " beams, taken as the no-return value";
    } else {
      note << "range_max " << kDefaultRangeMax << " m (default; no PARAM line or option gave one)";
    }
    report_.notes.push_back(note.str());
  }

  // Stable-sorts by stamp and returns how many entries were earlier than their predecessor.
  template <typename T, typename StampOf>
  static std::size_t SortByStamp(std::vector<T>& items, StampOf stamp_of) {
    std::size_t out_of_order = 0;
    for (std::size_t i = 1; i < items.size(); ++i) {
      if (stamp_of(items[i]) < stamp_of(items[i - 1])) ++out_of_order;
    }
    if (out_of_order > 0) {
      std::stable_sort(items.begin(), items.end(),
                       [&](const T& a, const T& b) { return stamp_of(a) < stamp_of(b); });
    }
    return out_of_order;
  }

  std::size_t SelectLaser(std::size_t line_count) const {
    const auto index_of = [](std::string_view name) -> std::optional<std::size_t> {
      for (std::size_t kind = 0; kind < kLaserKinds.size(); ++kind) {
        if (kLaserKinds[kind].name == name) return kind;
      }
      return std::nullopt;
    };
    std::string present;
    for (std::size_t kind = 0; kind < kLaserKinds.size(); ++kind) {
      if (scans_[kind].empty()) continue;
      present += (present.empty() ? "" : ", ") + std::string(kLaserKinds[kind].name) + " × " +
                 std::to_string(scans_[kind].size());
    }
    if (!options_.laser_message.empty()) {
      const std::optional<std::size_t> kind = index_of(options_.laser_message);
      if (!kind) {
        throw InputError(path_ + ": laser_message '" + options_.laser_message +
                         "' is not a CARMEN laser message (FLASER, RLASER, ROBOTLASER1, "
                         "ROBOTLASER2, RAWLASER1..4)");
      }
      if (scans_[*kind].empty()) {
        throw InputError(path_ + ": no " + options_.laser_message + " lines (the log has " +
                         (present.empty() ? std::string("no laser scans") : present) + ")");
      }
      return *kind;
    }
    for (const std::string_view name : kDefaultLaserPreference) {
      const std::size_t kind = *index_of(name);
      if (!scans_[kind].empty()) return kind;
    }
    throw InputError(path_ + ": no laser scans in " + std::to_string(line_count) + " lines " +
                     (present.empty() ? std::string("(no FLASER, ROBOTLASER1 or RAWLASER1 lines)")
                                      : "(only " + present + "; choose one with laser_message)"));
  }

  void ParseOdom(const LineFields& fields) {
    constexpr std::string_view kOdom = "ODOM";
    fields.ExpectSize(kOdomFields, {kOdom, ""}, 0);
    OdometrySample sample;
    sample.pose = fields.ParsePose(1, kOdom, "x", "y", "theta");
    fields.Finite(4, {kOdom, "tv"});
    fields.Finite(5, {kOdom, "rv"});
    fields.Finite(6, {kOdom, "accel"});
    sample.stamp = fields.Finite(7, {kOdom, "ipc_timestamp"});
    fields.Finite(9, {kOdom, "logger_timestamp"});
    odometry_.push_back(sample);
  }

  void ParseParam(const LineFields& fields, std::size_t line_number) {
    const std::string_view name = fields.Text(1, {"PARAM", "name"});
    const FieldName field{"PARAM", name};
    const std::string_view value_text = fields.Text(2, field);
    enum class Effect { kRangeMax, kFovDegrees, kOffsetX, kOffsetY };
    struct Setting {
      std::string_view name;
      LaserSettings* laser;
      Effect effect;
    };
    const std::array<Setting, 10> settings = {{
        {"robot_front_laser_max", &front_, Effect::kRangeMax},
        {"robot_rear_laser_max", &rear_, Effect::kRangeMax},
        {"robot_front_laser_fov", &front_, Effect::kFovDegrees},
        {"laser_front_laser_fov", &front_, Effect::kFovDegrees},
        {"robot_rear_laser_fov", &rear_, Effect::kFovDegrees},
        {"laser_rear_laser_fov", &rear_, Effect::kFovDegrees},
        {"robot_frontlaser_offset", &front_, Effect::kOffsetX},
        {"robot_rearlaser_offset", &rear_, Effect::kOffsetX},
        {"robot_frontlaser_side_offset", &front_, Effect::kOffsetY},
        {"robot_rearlaser_side_offset", &rear_, Effect::kOffsetY},
    }};
    const auto setting = std::find_if(settings.begin(), settings.end(),
                                      [&](const Setting& s) { return s.name == name; });
    if (setting == settings.end() || !options_.use_params) {
      ++report_.skipped["PARAM " + std::string(name)];
      return;
    }
    const double value = fields.Finite(2, field);
    switch (setting->effect) {
      case Effect::kRangeMax:
        if (value <= 0.0) fields.Fail(field, "range must be positive", value_text);
        setting->laser->range_max = value;
        break;
      case Effect::kFovDegrees:
        if (value <= 0.0 || value > 360.0) {
          fields.Fail(field, "field of view must be in (0, 360] degrees", value_text);
        }
        setting->laser->fov = value * std::numbers::pi / 180.0;
        break;
      case Effect::kOffsetX:
        setting->laser->mount.x = value;
        break;
      case Effect::kOffsetY:
        setting->laser->mount.y = value;
        break;
    }
    report_.notes.push_back("line " + std::to_string(line_number) + ": applied PARAM " +
                            std::string(name) + " " + std::string(value_text));
  }

  ParsedScan ParseLaser(const LineFields& fields, const LaserKind& kind) {
    const std::string_view message = kind.name;
    ParsedScan parsed;
    LaserScan& scan = parsed.scan;
    scan.range_min = options_.range_min;
    const LaserSettings& settings = kind.side == LaserSide::kRear ? rear_ : front_;

    std::size_t first_range = 0;
    std::size_t beams = 0;
    std::size_t trailing = 0;
    if (kind.format == LaserFormat::kFlaser) {
      beams = fields.Count(1, {message, "num_readings"});
      first_range = 2;
      trailing = kFlaserTrailingFields;
      fields.ExpectSize(first_range + beams + trailing, {message, "num_readings"}, 1);
      const BeamAngles angles =
          settings.fov ? FieldOfViewLayout(beams, *settings.fov) : HalfCircleLayout(beams);
      scan.angle_min = settings.angle_min.value_or(angles.angle_min);
      scan.angle_increment = angles.angle_increment;
      scan.range_max = settings.range_max;
      scan.mount = settings.mount;
    } else {
      fields.Finite(1, {message, "laser_type"});
      scan.angle_min = fields.Finite(2, {message, "start_angle"});
      fields.Finite(3, {message, "fov"});
      scan.angle_increment = fields.Finite(4, {message, "angular_res"});
      // A laser without a range limit may say "inf" (our writer does for such scans).
      scan.range_max = fields.Parse<double>(5, {message, "max_range"});
      if (!(scan.range_max > 0.0))
        fields.Fail({message, "max_range"}, "must be positive", fields[5]);
      fields.Finite(6, {message, "accuracy"});
      fields.Finite(7, {message, "remission_mode"});
      beams = fields.Count(8, {message, "num_readings"});
      first_range = 9;
      trailing = kind.format == LaserFormat::kRobotLaser ? kRobotLaserTrailingFields
                                                         : kRawLaserTrailingFields;
      const std::size_t remissions_index = first_range + beams;
      if (remissions_index >= fields.size()) {
        fields.Fail({message, "num_readings"}, "more readings announced than the line holds",
                    fields[8]);
      }
      const std::size_t remissions = fields.Count(remissions_index, {message, "num_remissions"});
      const std::size_t expected = remissions_index + 1 + remissions + trailing;
      if (fields.size() != expected) {
        fields.Fail({message, "num_readings / num_remissions"},
                    "the line's field count does not fit these counts: expected " +
                        std::to_string(expected) + " fields in all, found " +
                        std::to_string(fields.size()),
                    std::string(fields[8]) + " / " + std::string(fields[remissions_index]));
      }
      for (std::size_t i = 0; i < remissions; ++i) {
        fields.Parse<float>(remissions_index + 1 + i,
                            {message, "remission", static_cast<std::ptrdiff_t>(i)});
      }
      scan.mount = kind.side == LaserSide::kOther ? Pose2{} : settings.mount;
    }

    scan.ranges.resize(beams);
    for (std::size_t i = 0; i < beams; ++i) {
      scan.ranges[i] =
          fields.Parse<float>(first_range + i, {message, "range", static_cast<std::ptrdiff_t>(i)});
    }

    const std::size_t tail = fields.size() - trailing;
    std::size_t stamp_index = tail;
    if (kind.format == LaserFormat::kFlaser) {
      parsed.robot_pose = fields.ParsePose(tail, message, "x", "y", "theta");
      parsed.odometry = fields.ParsePose(tail + 3, message, "odom_x", "odom_y", "odom_theta");
      stamp_index = tail + 6;
    } else if (kind.format == LaserFormat::kRobotLaser) {
      const Pose2 laser = fields.ParsePose(tail, message, "laser_x", "laser_y", "laser_theta");
      const Pose2 robot = fields.ParsePose(tail + 3, message, "robot_x", "robot_y", "robot_theta");
      constexpr std::array<std::string_view, 5> kMotionFields = {
          "laser_tv", "laser_rv", "forward_safety_dist", "side_safety_dist", "turn_axis"};
      for (std::size_t i = 0; i < kMotionFields.size(); ++i) {
        fields.Finite(tail + 6 + i, {message, kMotionFields[i]});
      }
      // Laser and robot pose are logged in the same frame, so their difference is the mount; the
      // robot pose is CARMEN's odometry and also the only logged pose.
      scan.mount = geometry::Relative(robot, laser);
      parsed.robot_pose = robot;
      parsed.odometry = robot;
      stamp_index = tail + 11;
    }
    scan.stamp = fields.Finite(stamp_index, {message, "ipc_timestamp"});
    fields.Finite(stamp_index + 2, {message, "logger_timestamp"});
    if (options_.layout) ApplyBeamLayout(scan, *options_.layout);
    return parsed;
  }

  const std::string& path_;
  const CarmenOptions& options_;
  ReadReport& report_;
  LaserSettings front_;
  LaserSettings rear_;
  std::array<std::vector<ParsedScan>, kLaserKinds.size()> scans_;
  std::vector<OdometrySample> odometry_;
};

}  // namespace

Log ReadCarmenLog(const std::filesystem::path& path, const CarmenOptions& options,
                  ReadReport* report) {
  ReadReport local_report;
  ReadReport& out = report != nullptr ? *report : local_report;
  LineReader reader(path);
  CarmenParser parser(reader.path_text(), options, out);
  while (const std::optional<std::string_view> line = reader.Next()) {
    parser.ParseLine(reader.line_number(), *line);
  }
  return parser.Finish(reader.line_number());
}

}  // namespace dgmap::io
