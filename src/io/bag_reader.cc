#include "io/bag_reader.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <numbers>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "io/bag_structure.h"
#include "io/odometry_interpolation.h"
#include "io/rosbag_access.h"

namespace dgmap::io {
namespace {

using geometry::Pose2;
namespace ra = rosbag_access;

constexpr std::string_view kTfTopic = "/tf";
constexpr std::string_view kTfStaticTopic = "/tf_static";
constexpr std::string_view kTfTypes[] = {"tf2_msgs/TFMessage", "tf/tfMessage"};
// A laser tilted more than this out of the base plane does not scan the plane the map is of.
constexpr double kMaxLaserTilt = 10.0 * std::numbers::pi / 180.0;

// Bag topics are stored with their leading slash; accept "scan" for "/scan".
std::string TopicName(const std::string& topic) {
  return topic.empty() || topic.front() == '/' ? topic : "/" + topic;
}

// tf frame ids lost their leading slash in ROS Hydro; old bags still have it.
std::string FrameName(const std::string& frame) {
  return !frame.empty() && frame.front() == '/' ? frame.substr(1) : frame;
}

// The stamps carry float error from the converters (tens of ns); the logs they came from have µs.
double RoundedStamp(const ra::Time& time) {
  const std::int64_t micros = static_cast<std::int64_t>(time.sec) * 1'000'000 +
                              (static_cast<std::int64_t>(time.nsec) + 500) / 1000;
  return static_cast<double>(micros) / 1e6;
}

double Yaw(const ra::Quaternion& q) {
  return std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
}

// A 3D rigid transform, enough to chain tf edges before projecting the result onto the plane.
struct Rigid3 {
  std::array<std::array<double, 3>, 3> rotation{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  std::array<double, 3> translation{0, 0, 0};
};

Rigid3 ToRigid3(const ra::TransformMessage& transform) {
  const ra::Quaternion& q = transform.rotation;
  const double norm = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  Rigid3 rigid;
  rigid.translation = transform.translation;
  if (!(norm > 0.0)) return rigid;  // an all-zero quaternion: taken as no rotation
  const double w = q.w / norm, x = q.x / norm, y = q.y / norm, z = q.z / norm;
  rigid.rotation = {{{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                     {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                     {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}}};
  return rigid;
}

// a ∘ b: b given in frame a, expressed in a's parent.
Rigid3 Compose(const Rigid3& a, const Rigid3& b) {
  Rigid3 result;
  for (int row = 0; row < 3; ++row) {
    for (int column = 0; column < 3; ++column) {
      result.rotation[row][column] = 0.0;
      for (int k = 0; k < 3; ++k) {
        result.rotation[row][column] += a.rotation[row][k] * b.rotation[k][column];
      }
    }
    result.translation[row] = a.translation[row];
    for (int k = 0; k < 3; ++k) result.translation[row] += a.rotation[row][k] * b.translation[k];
  }
  return result;
}

struct TfEdge {
  std::string parent;
  Rigid3 parent_from_child;
};
using TfEdges = std::map<std::string, TfEdge>;  // by child frame

// The transform base ← frame along the edges, or nullopt if the chain does not reach base.
std::optional<Rigid3> Chain(const TfEdges& edges, const std::string& base, std::string frame) {
  Rigid3 base_from_frame;
  for (int depth = 0; depth < 64 && frame != base; ++depth) {
    const auto edge = edges.find(frame);
    if (edge == edges.end()) return std::nullopt;
    base_from_frame = Compose(edge->second.parent_from_child, base_from_frame);
    frame = edge->second.parent;
  }
  if (frame != base) return std::nullopt;  // a cycle
  return base_from_frame;
}

struct Mount {
  Pose2 pose;
  bool upside_down = false;
};

template <typename T, typename StampOf>
std::size_t SortByStamp(std::vector<T>& items, StampOf stamp_of) {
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

class BagReader : public ra::MessageVisitor {
 public:
  BagReader(const std::string& path, const BagOptions& options, ReadReport& report)
      : path_(path), options_(options), report_(report), bag_(path) {}

  Log Read() {
    for (const ra::Connection& connection : bag_.Connections()) {
      topics_[connection.topic] = connection.datatype;
    }
    scan_topic_ = TopicName(options_.scan_topic);
    odom_topic_ = TopicName(options_.odom_topic);
    RequireTopic(scan_topic_, {"sensor_msgs/LaserScan"});
    odom_from_tf_ = options_.use_tf || topics_.count(odom_topic_) == 0;
    if (odom_from_tf_) {
      if (topics_.count(std::string(kTfTopic)) == 0) {
        throw InputError(
            path_ + ": no odometry: " +
            (options_.use_tf ? "use_tf is set" : "topic '" + odom_topic_ + "' not found") +
            " and there is no '/tf' topic (the bag has: " + TopicList() + ")");
      }
      RequireTopic(std::string(kTfTopic), kTfTypes);
      report_.notes.push_back("odometry from /tf (" + options_.odom_frame + " → " +
                              options_.base_frame + ")");
    } else {
      RequireTopic(odom_topic_, {"nav_msgs/Odometry"});
    }
    std::vector<std::string> wanted = {scan_topic_,
                                       odom_from_tf_ ? std::string(kTfTopic) : odom_topic_};
    if (topics_.count(std::string(kTfStaticTopic)) != 0) {
      RequireTopic(std::string(kTfStaticTopic), kTfTypes);
      wanted.emplace_back(kTfStaticTopic);
    }
    for (const auto& [topic, type] : topics_) {
      if (std::find(wanted.begin(), wanted.end(), topic) == wanted.end()) {
        report_.skipped[topic + " (" + type + ")"] += bag_.MessageCount(topic);
      }
    }
    // One pass over the chunks for all topics: decompressing chunks is most of the time.
    bag_.Read(wanted, *this);
    if (odom_from_tf_) tf_read_ = true;
    return Assemble();
  }

  void OnScan(const std::string& topic, const ra::ScanMessage& message) override {
    if (topic != scan_topic_) return;
    geometry::LaserScan scan;
    scan.stamp = RoundedStamp(message.stamp);
    scan.angle_min = message.angle_min;
    scan.angle_increment = message.angle_increment;
    scan.range_min = message.range_min;
    scan.range_max = message.range_max;
    if (!std::isfinite(scan.angle_min) || !std::isfinite(scan.angle_increment)) {
      throw InputError(path_ + ": topic '" + scan_topic_ + "' message " +
                       std::to_string(scans_.size()) + ": angle_min or angle_increment not finite");
    }
    scan.ranges = message.ranges;
    if (options_.layout) {
      ApplyBeamLayout(scan, *options_.layout);
    } else if (IsConvertersHalfCircleGuess(scan)) {
      if (guessed_layouts_++ == 0) guessed_beams_ = scan.beam_count();
      ApplyBeamLayout(scan, {BeamLayoutOverride::Kind::kHalfCircle, 0.0});
    }
    const std::string frame = FrameName(message.frame_id);
    const auto known = std::find(scan_frames_.begin(), scan_frames_.end(), frame);
    scan_frame_index_.push_back(static_cast<std::size_t>(known - scan_frames_.begin()));
    if (known == scan_frames_.end()) scan_frames_.push_back(frame);
    scans_.push_back(std::move(scan));
  }

  void OnOdometry(const std::string& topic, const ra::OdometryMessage& message) override {
    if (topic != odom_topic_ || odom_from_tf_) return;
    if (odometry_.empty() && FrameName(message.child_frame_id) != options_.base_frame) {
      report_.notes.push_back(odom_topic_ + " child_frame_id '" + message.child_frame_id +
                              "' is not base_frame '" + options_.base_frame +
                              "'; taken as the base frame");
    }
    odometry_.push_back({RoundedStamp(message.stamp),
                         {message.position[0], message.position[1], Yaw(message.orientation)}});
  }

  // /tf_static edges keep their first value. On /tf the odom → base edge is the odometry, and the
  // other edges are kept (first value) in case the laser mount is only published there.
  void OnTransforms(const std::string& topic,
                    const std::vector<ra::TransformMessage>& transforms) override {
    const bool is_static = topic == kTfStaticTopic;
    if (!is_static && topic != kTfTopic) return;
    for (const ra::TransformMessage& transform : transforms) {
      const std::string parent = FrameName(transform.frame_id);
      const std::string child = FrameName(transform.child_frame_id);
      if (!is_static && parent == options_.odom_frame && child == options_.base_frame) {
        if (odom_from_tf_) {
          odometry_.push_back(
              {RoundedStamp(transform.stamp),
               {transform.translation[0], transform.translation[1], Yaw(transform.rotation)}});
        }
        continue;
      }
      if (!is_static && tf_edges_seen_.size() < 20) tf_edges_seen_.insert(parent + " → " + child);
      (is_static ? static_edges_ : dynamic_edges_)
          .try_emplace(child, TfEdge{parent, ToRigid3(transform)});
    }
  }

 private:
  template <typename Types>
  void RequireTopic(const std::string& topic, const Types& types) const {
    const auto found = topics_.find(topic);
    if (found == topics_.end()) {
      throw InputError(path_ + ": topic '" + topic + "' not found (the bag has: " + TopicList() +
                       ")");
    }
    if (std::find(std::begin(types), std::end(types), found->second) == std::end(types)) {
      throw InputError(path_ + ": topic '" + topic + "' has type " + found->second + ", expected " +
                       std::string(*std::begin(types)));
    }
  }
  void RequireTopic(const std::string& topic, std::initializer_list<std::string_view> types) const {
    RequireTopic<std::initializer_list<std::string_view>>(topic, types);
  }

  std::string TopicList() const {
    std::string list;
    for (const auto& [topic, type] : topics_) {
      list += (list.empty() ? "" : ", ") + topic + " (" + type + ")";
    }
    return list.empty() ? "no topics" : list;
  }

  Mount ResolveMount(const std::string& frame) {
    if (frame.empty() || frame == options_.base_frame) return {};
    std::optional<Rigid3> base_from_laser = Chain(static_edges_, options_.base_frame, frame);
    std::string source = "/tf_static";
    if (!base_from_laser && topics_.count(std::string(kTfTopic)) != 0) {
      if (!tf_read_) {
        bag_.Read({std::string(kTfTopic)}, *this);
        tf_read_ = true;
      }
      TfEdges all = static_edges_;
      all.insert(dynamic_edges_.begin(), dynamic_edges_.end());
      base_from_laser = Chain(all, options_.base_frame, frame);
      source = "/tf (first transform)";
    }
    if (!base_from_laser) {
      report_.notes.push_back("no transform " + options_.base_frame + " → " + frame +
                              " on /tf_static or /tf: laser taken to be at the base origin");
      return {};
    }
    const auto& r = base_from_laser->rotation;
    // The laser's z axis in the base frame: up for a normal laser, down for one rolled by π.
    const double tilt = std::acos(std::min(1.0, std::abs(r[2][2])));
    if (tilt > kMaxLaserTilt) {
      throw InputError(path_ + ": laser frame '" + frame + "' is tilted by " +
                       std::to_string(tilt * 180.0 / std::numbers::pi) + " degrees against '" +
                       options_.base_frame + "' (" + source + "): not a planar scan");
    }
    // The laser's x axis gives the yaw in both orientations; upside down, its y axis points to the
    // base's right, which MirrorUpsideDown accounts for.
    Mount mount;
    mount.pose = {base_from_laser->translation[0], base_from_laser->translation[1],
                  std::atan2(r[1][0], r[0][0])};
    mount.upside_down = r[2][2] < 0.0;
    report_.notes.push_back(
        "laser mount " + options_.base_frame + " → " + frame + " from " + source + ": x " +
        std::to_string(mount.pose.x) + " y " + std::to_string(mount.pose.y) + " yaw " +
        std::to_string(mount.pose.theta) + (mount.upside_down ? " (upside down)" : ""));
    return mount;
  }

  Log Assemble() {
    if (scans_.empty()) throw InputError(path_ + ": topic '" + scan_topic_ + "' has no messages");
    if (odometry_.empty()) {
      if (!odom_from_tf_) throw InputError(path_ + ": topic '" + odom_topic_ + "' has no messages");
      std::string seen;
      for (const std::string& edge : tf_edges_seen_) seen += (seen.empty() ? "" : ", ") + edge;
      throw InputError(path_ + ": topic '/tf' has no transform " + options_.odom_frame + " → " +
                       options_.base_frame + " (it has: " + (seen.empty() ? "none" : seen) + ")");
    }
    report_.reordered += SortByStamp(odometry_, [](const OdometrySample& s) { return s.stamp; });
    if (guessed_layouts_ > 0) {
      const std::string n = std::to_string(guessed_beams_);
      report_.warnings.push_back(
          std::to_string(guessed_layouts_) + " of " + std::to_string(scans_.size()) + " scans on '" +
          scan_topic_ + "' declare " + n + " beams over exactly 180° (180°/" +
          std::to_string(guessed_beams_ - 1) +
          " apart), which no scanner reads (a 180° scanner has an odd count, one beam straight "
          "ahead): taken as a log converted from CARMEN FLASER lines, which carry no angles, and "
          "laid out as such a scanner's " + n + " beams (180°/" + n +
          " apart, centred); --beam-layout recorded keeps the declared angles");
    }

    std::vector<Mount> mounts;
    for (const std::string& frame : scan_frames_) mounts.push_back(ResolveMount(frame));

    Log log;
    log.source = path_;
    log.frames.reserve(scans_.size());
    for (std::size_t i = 0; i < scans_.size(); ++i) {
      geometry::SensorFrame frame;
      frame.scan = std::move(scans_[i]);
      const Mount& mount = mounts[scan_frame_index_[i]];
      frame.scan.mount = mount.pose;
      if (mount.upside_down) geometry::MirrorUpsideDown(frame.scan);
      const InterpolatedOdometry odometry =
          OdometryAt(odometry_, frame.scan.stamp, options_.odometry_at_scan);
      frame.odometry = odometry.pose;
      if (odometry.clamped) ++report_.odometry_clamped;
      log.frames.push_back(std::move(frame));
    }
    // Bags are in receive order; header stamps of one topic can still step back.
    report_.reordered +=
        SortByStamp(log.frames, [](const geometry::SensorFrame& f) { return f.scan.stamp; });
    log.odometry = std::move(odometry_);
    return log;
  }

  const std::string& path_;
  const BagOptions& options_;
  ReadReport& report_;
  ra::BagFile bag_;
  std::map<std::string, std::string> topics_;  // topic → message type
  std::string scan_topic_;
  std::string odom_topic_;
  bool odom_from_tf_ = false;
  bool tf_read_ = false;
  std::vector<geometry::LaserScan> scans_;
  std::vector<std::string> scan_frames_;       // distinct laser frame ids
  std::vector<std::size_t> scan_frame_index_;  // per scan, into scan_frames_
  std::size_t guessed_layouts_ = 0;  // scans laid out anew by IsConvertersHalfCircleGuess
  std::size_t guessed_beams_ = 0;    // the first such scan's beam count
  std::vector<OdometrySample> odometry_;
  TfEdges static_edges_;
  TfEdges dynamic_edges_;
  std::set<std::string> tf_edges_seen_;
};

}  // namespace

Log ReadBag(const std::filesystem::path& path, const BagOptions& options, ReadReport* report) {
  ReadReport local_report;
  const std::string path_text = path.string();
  try {
    CheckBagStructure(path);  // before rosbag, which crashes on some damage instead of throwing
    BagReader reader(path_text, options, report != nullptr ? *report : local_report);
    return reader.Read();
  } catch (const InputError&) {
    throw;
  } catch (const rosbag_access::BagAccessError& error) {
    throw InputError(path_text + ": " + error.what());
  } catch (const std::exception& error) {
    // E.g. an allocation failure from a damaged length field.
    throw InputError(path_text + ": cannot read the bag: " + error.what());
  }
}

bool HasBagSupport() { return true; }

}  // namespace dgmap::io
