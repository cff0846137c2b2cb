#pragma once
// One SLAM run over a stream of frames: the particle filter plus the bookkeeping that outputs need
// (stamps and odometry of every frame, the processed scans). No I/O, clocks or threads of its own:
// what runs beside the filter runs on the back end's (MatchingBackend::Background).

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <span>
#include <optional>
#include <string>
#include <vector>

#include "filter/between_updates.h"
#include "filter/particle_filter.h"

namespace dgmap::filter {

struct StampedFramePose {
  double stamp = 0.0;
  geometry::Pose2 pose;
  bool processed = false;  // the filter updated on this frame
};

class SlamSession {
 public:
  // The scan of a frame (its index in the order the frames were added), or null when it has none
  // (AddOdometry). An offline caller that holds its log gives this so that the frames between
  // updates can be matched against the final map (TrajectoryOptions::matched_final_map) without
  // the session keeping a copy of every scan.
  using ScanSource = std::function<const geometry::LaserScan*(std::uint64_t frame)>;
  // `final_scans`: see ScanSource; it is called only from BestTrajectory, and only with
  // matched_final_map (then the window matching during the run is skipped).
  SlamSession(const SlamOptions& options, MatchingBackend& backend, ScanSource final_scans = {});
  // Waits for the between-update matching the back end may still run (MatchingBackend::Background).
  ~SlamSession();
  SlamSession(const SlamSession&) = delete;
  SlamSession& operator=(const SlamSession&) = delete;

  // Adds the next frame. A frame whose odometry lies more than kOdometryJumpLimit from the
  // previous frame's is taken as an odometry reset or a corrupt sample: the filter sees no motion
  // for it, and the odometry after it continues from there (StepOutcome::odometry_jump reports it).
  StepOutcome Add(const geometry::SensorFrame& frame);
  // Adds a frame whose scan was dropped (a real-time front end fell behind): the filter moves its
  // particles by the odometry step (ParticleFilter::ProcessOdometry; with laser_odometry, the front
  // end's wheel-only step) and the frame gets a pose in BestTrajectory like any frame between
  // updates, except that BetweenUpdates::kMatched has no scan of it to match (its spread pose,
  // smoothed with its matched neighbours').
  StepOutcome AddOdometry(double stamp, const geometry::Pose2& odometry);

  // Tells the session the frame that Add will get after those announced so far (an offline run
  // knows them): the laser-odometry front end (options.laser_odometry), which depends only on the
  // frames, then runs ahead on the back end's threads while the filter matches, and Add takes its
  // result. Only where the back end runs background jobs beside the caller
  // (MatchingBackend::ConcurrentBackground) and the front end is on; elsewhere it does nothing.
  // The results are those without it, bit for bit. Once a frame was announced, every Add must get
  // the next announced frame (an unannounced one is announced by Add itself), and AddOdometry may
  // only come when no announced frame waits (std::logic_error otherwise).
  void Announce(const geometry::SensorFrame& frame);
  // How many frames ahead of Add an offline run announces.
  static constexpr std::size_t kAnnounceAhead = 48;

  // GMapping prints "the odometry has a big jump here" when the odometry moved more than 20 m
  // between two filter updates, and goes on, wherever the bad value leads (a sample at 1e6 m grows
  // every particle's map to match and runs out of memory). 20 m between two scans is no motion a
  // robot makes, so here the step is dropped instead.
  static constexpr double kOdometryJumpLimit = 20.0;
  // What a front end tells its user of StepOutcome::odometry_jump.
  static std::string OdometryJumpWarning(double metres, double stamp);

  const ParticleFilter& filter() const { return filter_; }
  std::uint64_t frames() const { return odometry_.size(); }

  // One pose per frame, from the best particle's trajectory: its corrected pose on processed
  // frames, and between them what options.trajectory.between_updates says (by default the last
  // corrected pose composed with the odometry increment). The processed frames' poses are the same
  // in every mode; the other modes look at later processed scans, so they suit offline output.
  std::vector<StampedFramePose> BestTrajectory() const;

  // The map as slam_gmapping publishes it: the processed scans registered along the best
  // trajectory with free space traced along every beam.
  grid::OccupancyGrid BuildMap() const;

  // Scans kept for BetweenUpdates::kMatched: those of the frames whose interval is not matched yet.
  std::size_t pending_scans() const { return pending_.size(); }

  // Processed scans on each side of an interval between two updates that make up the map its
  // frames are matched against in BetweenUpdates::kMatched (about five metres of travel at the
  // default linearUpdate): an interval is matched once this many updates follow it.
  static constexpr std::size_t kMatchWindow = 5;
  // At most this many scans wait for their interval (a robot that stands still for long does not
  // update); the frames beyond keep their spread pose.
  static constexpr std::size_t kMaxPendingScans = 4096;
  // matched_timing_noise: the stamps' jitter (StampJitter) is taken over at most this many of the
  // latest frames when an interval is matched during the run (bounded cost in a long run).
  static constexpr std::size_t kJitterFrames = 2048;

 private:
  struct PendingScan {
    std::size_t frame;
    geometry::LaserScan scan;
  };

  // BetweenUpdates::kMatched: what matching the frames of one interval (between two updates; the
  // last one is open) needs, owned, so that it can run while the filter goes on, and its result:
  // for every frame of the interval its matched pose relative to its spread pose.
  struct IntervalWork {
    std::size_t first = 0;                  // the frame of the interval's first update
    std::vector<geometry::Pose2> odometry;  // frames first … last
    OdometryTiming timing;                  // matched_timing_noise: the interval's, else none
    geometry::Pose2 start;
    std::optional<geometry::Pose2> end;     // the next update's pose; none when open
    std::vector<geometry::Pose2> map_poses;  // the processed scans around it, at the window's poses
    std::vector<const geometry::LaserScan*> map_scans;  // into processed_scans_ (a deque: stable)
    std::vector<PendingScan> frames;         // the interval's frames whose scans were kept
    std::vector<geometry::Pose2> offsets;    // the result, index 0 = frame `first`
  };
  // The work of interval `interval` (between updates interval and interval + 1) at the poses
  // `window` (the best trajectory's, processed scans window_first …).
  IntervalWork PrepareInterval(std::size_t interval, std::span<const TrajectoryPoint> window,
                               std::size_t window_first) const;
  // Fills work.offsets, matching the frames with for_each; touches nothing else of the session
  // (it may run on another thread).
  void MatchInterval(IntervalWork& work, const MatchingBackend::ForEachFunction& for_each) const;
  static void ApplyInterval(const IntervalWork& work, std::vector<geometry::Pose2>& offsets);
  // Hands every interval that has kMatchWindow updates after it to the back end's Background as
  // one batch, and forgets its scans. FinishBackground waits for the batches and applies them to
  // match_offsets_.
  void MatchReadyIntervals();
  void FinishBackground();

  // The input odometry re-anchored after jumps (see Add), and the step dropped as a jump or 0.
  struct Reanchoring {
    geometry::Pose2 pose;
    double jump = 0.0;
  };
  Reanchoring Reanchor(const geometry::Pose2& raw);
  // The front end's step for a frame of Add (run here, or taken from the announced frames).
  struct FrontEndFrame {
    Reanchoring odometry;
    geometry::SensorFrame frame;  // with the re-anchored odometry
    LaserOdometryStep step;
  };
  FrontEndFrame TakeAnnounced(const geometry::SensorFrame& input);
  // The rest of Add: the filter's step and the bookkeeping.
  StepOutcome ProcessFrame(const geometry::SensorFrame& frame, const Reanchoring& odometry,
                           const std::optional<matching::Matrix3>& motion_covariance,
                           bool heading_check_fired);
  // Runs the front end over the announced frames not started yet, at most `most` of them (on
  // whichever thread owns it); PostAhead gives that to the back end's Background.
  void RunAhead(std::size_t most);
  void PostAhead();
  // Frames per background job: short jobs, so that a step's particles soon find the thread free
  // (and on the distributed back ends' idle threads, where a job is a thread, not too many).
  static constexpr std::size_t kFramesPerJob = 4;

  ParticleFilter filter_;
  std::optional<LaserOdometry> laser_odometry_;  // when options.laser_odometry.enabled
  std::optional<geometry::Pose2> last_raw_odometry_;
  geometry::Pose2 odometry_offset_;  // identity until the first jump
  std::optional<geometry::Pose2> last_reanchored_;  // the previous frame's re-anchored odometry
  std::vector<double> stamps_;
  // The odometry the filter took: the input's (re-anchored), or the laser odometry's.
  std::vector<geometry::Pose2> odometry_;
  std::deque<geometry::LaserScan> processed_scans_;  // in processing order
  std::vector<std::uint64_t> processed_frames_;
  // BetweenUpdates::kMatched: the scans of the frames after the first unmatched interval, and for
  // every frame of the matched intervals its matched pose relative to its spread pose (identity
  // where not matched); intervals below next_interval_ are done.
  std::deque<PendingScan> pending_;
  // TrajectoryOptions::matched_final_map with a ScanSource: the frames between updates are matched
  // after the run against the final map, not during it against a window.
  bool MatchesAgainstFinalMap() const;
  // The poses of the frames between updates matched against the whole map of the final best
  // trajectory (matched_final_map).
  void MatchAgainstFinalMap(std::span<const TrajectoryPoint> corrected,
                            std::vector<StampedFramePose>& poses) const;
  std::vector<geometry::Pose2> match_offsets_;
  std::size_t next_interval_ = 0;
  // Batches of intervals given to backend_.Background and not applied yet (a deque: a job holds a
  // pointer to its batch); at most kMaxBackgroundBatches before the session waits for them.
  std::deque<std::vector<IntervalWork>> in_flight_;
  static constexpr std::size_t kMaxBackgroundBatches = 16;
  // Announce: the frames announced and not taken by Add yet, in order, and who runs the front end
  // over them. Guarded by ahead_mutex_; the front end (laser_odometry_) is used by the owner alone.
  struct AheadFrame {
    FrontEndFrame work;
    bool done = false;
  };
  enum class AheadOwner { kNone, kPosted, kRunning };
  std::mutex ahead_mutex_;
  std::condition_variable ahead_ready_;
  std::deque<AheadFrame> ahead_;
  std::size_t ahead_next_ = 0;  // index in ahead_ of the first frame the front end has not started
  AheadOwner ahead_owner_ = AheadOwner::kNone;
  std::exception_ptr ahead_error_;
  bool announcing_ = false;  // Announce took a frame (main thread only)
  MatchingBackend& backend_;
  ScanSource final_scans_;
};

}  // namespace dgmap::filter
