#include "filter/slam_session.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <stdexcept>
#include <utility>

namespace dgmap::filter {
namespace {

// kMatched: the motion model's noise of the odometry in the smoothing, times matched_odometry_noise.
MotionModelOptions SmoothingOdometryNoise(const SlamOptions& options) {
  MotionModelOptions noise = options.motion;
  if (const double scale = options.trajectory.matched_odometry_noise; scale != 1.0) {
    noise.srr *= scale;
    noise.srt *= scale;
    noise.str *= scale;
    noise.stt *= scale;
  }
  return noise;
}

}  // namespace

SlamSession::SlamSession(const SlamOptions& options, MatchingBackend& backend, ScanSource final_scans)
    : filter_(options, backend), backend_(backend), final_scans_(std::move(final_scans)) {
  if (options.laser_odometry.enabled || options.laser_odometry.check)
    laser_odometry_.emplace(options.laser_odometry, options.motion, options.matcher, options.grid);
}

SlamSession::~SlamSession() {
  try {
    backend_.WaitBackground();
  } catch (...) {
    // The job's failure is the caller's only through FinishBackground; here it is too late.
  }
}

StepOutcome SlamSession::Add(const geometry::SensorFrame& input) {
  if (announcing_) {
    // The front end ran ahead on the announced frames (see Announce): the same steps, in order.
    FrontEndFrame work = TakeAnnounced(input);
    std::optional<matching::Matrix3> motion_covariance;
    if (work.step.engaged) {
      work.frame.odometry = work.step.filter_odometry;
      motion_covariance = work.step.increment_covariance;
    }
    return ProcessFrame(work.frame, work.odometry, motion_covariance, work.step.engaged_now);
  }
  // The odometry the filter and the outputs see: the input's, re-anchored after every jump.
  const Reanchoring odometry = Reanchor(input.odometry);
  std::optional<geometry::SensorFrame> reanchored;
  if (odometry.pose != input.odometry) {
    reanchored.emplace(input);
    reanchored->odometry = odometry.pose;
  }
  std::optional<matching::Matrix3> motion_covariance;
  bool heading_check_fired = false;
  if (laser_odometry_) {
    // Once engaged (laser_odometry, or the heading check fired) the filter takes the front end's
    // pose as its odometry, with the front end's noise; before, the wheels' pose untouched.
    const LaserOdometryStep step = laser_odometry_->Add(reanchored ? *reanchored : input);
    heading_check_fired = step.engaged_now;
    if (step.engaged) {
      if (!reanchored) reanchored.emplace(input);
      reanchored->odometry = step.filter_odometry;
      motion_covariance = step.increment_covariance;
    }
  }
  return ProcessFrame(reanchored ? *reanchored : input, odometry, motion_covariance,
                      heading_check_fired);
}

StepOutcome SlamSession::ProcessFrame(const geometry::SensorFrame& frame,
                                      const Reanchoring& odometry,
                                      const std::optional<matching::Matrix3>& motion_covariance,
                                      bool heading_check_fired) {
  StepOutcome outcome = filter_.ProcessScan(frame, motion_covariance);
  outcome.heading_check_fired = heading_check_fired;
  outcome.odometry_jump = odometry.jump;
  outcome.implausible_ranges = frame.scan.implausible_count();
  stamps_.push_back(frame.scan.stamp);
  odometry_.push_back(frame.odometry);
  const bool matched = filter_.options().trajectory.between_updates == BetweenUpdates::kMatched;
  if (outcome.processed) {
    processed_scans_.push_back(frame.scan);
    processed_frames_.push_back(odometry_.size() - 1);
    if (matched && !MatchesAgainstFinalMap()) MatchReadyIntervals();  // else all after the run
  } else if (matched && !MatchesAgainstFinalMap() && pending_.size() < kMaxPendingScans) {
    pending_.push_back({odometry_.size() - 1, frame.scan});
  }
  if (matched) match_offsets_.emplace_back();
  return outcome;
}

void SlamSession::Announce(const geometry::SensorFrame& input) {
  if (!laser_odometry_ || !backend_.ConcurrentBackground()) return;
  announcing_ = true;
  AheadFrame entry;
  entry.work.odometry = Reanchor(input.odometry);
  entry.work.frame = input;
  entry.work.frame.odometry = entry.work.odometry.pose;
  bool post = false;
  {
    std::lock_guard lock(ahead_mutex_);
    ahead_.push_back(std::move(entry));
    if (ahead_owner_ == AheadOwner::kNone && ahead_.size() - ahead_next_ >= kFramesPerJob) {
      ahead_owner_ = AheadOwner::kPosted;
      post = true;
    }
  }
  if (post) PostAhead();
}

void SlamSession::PostAhead() {
  backend_.Background([this](const MatchingBackend::ForEachFunction&) {
    {
      std::lock_guard lock(ahead_mutex_);
      // Add may have run the frames itself meanwhile (the pool was busy); then another job owns
      // them, or none is needed.
      if (ahead_owner_ != AheadOwner::kPosted) return;
      ahead_owner_ = AheadOwner::kRunning;
    }
    RunAhead(kFramesPerJob);
  });
}

SlamSession::FrontEndFrame SlamSession::TakeAnnounced(const geometry::SensorFrame& input) {
  bool empty;
  {
    std::lock_guard lock(ahead_mutex_);
    empty = ahead_.empty();
  }
  if (empty) Announce(input);
  std::unique_lock lock(ahead_mutex_);
  AheadFrame& front = ahead_.front();
  if (front.work.frame.scan.stamp != input.scan.stamp ||
      front.work.frame.scan.ranges.size() != input.scan.ranges.size())
    throw std::logic_error("SlamSession::Add: the frame is not the one announced next");
  while (!front.done) {
    if (ahead_error_) std::rethrow_exception(ahead_error_);
    if (ahead_owner_ == AheadOwner::kRunning) {
      ahead_ready_.wait(lock);
      continue;
    }
    // Not started (no job yet, or its job still waits in the queue): run the frames here.
    ahead_owner_ = AheadOwner::kRunning;
    lock.unlock();
    RunAhead(std::numeric_limits<std::size_t>::max());
    lock.lock();
  }
  FrontEndFrame work = std::move(front.work);
  ahead_.pop_front();
  --ahead_next_;
  return work;
}

void SlamSession::RunAhead(std::size_t most) {
  std::unique_lock lock(ahead_mutex_);
  for (std::size_t ran = 0; ahead_next_ < ahead_.size(); ++ran) {
    if (ran == most) {
      // Gives the thread back (a step's particles may wait for it) and queues the rest.
      ahead_owner_ = AheadOwner::kPosted;
      lock.unlock();
      PostAhead();
      return;
    }
    // The element stays where it is while others are added and taken (a deque), and Add takes it
    // only once it is done.
    AheadFrame* const next = &ahead_[ahead_next_++];
    lock.unlock();
    LaserOdometryStep step;
    try {
      step = laser_odometry_->Add(next->work.frame);
    } catch (...) {
      lock.lock();
      ahead_error_ = std::current_exception();
      ahead_owner_ = AheadOwner::kNone;
      ahead_ready_.notify_all();
      return;
    }
    lock.lock();
    next->work.step = step;
    next->done = true;
    ahead_ready_.notify_all();
  }
  ahead_owner_ = AheadOwner::kNone;
  ahead_ready_.notify_all();
}

StepOutcome SlamSession::AddOdometry(double stamp, const geometry::Pose2& input) {
  if (announcing_) {
    // With no announced frame waiting nobody runs the front end (its last owner finished it).
    std::lock_guard lock(ahead_mutex_);
    if (!ahead_.empty())
      throw std::logic_error("SlamSession::AddOdometry: announced frames are waiting for Add");
    if (ahead_error_) std::rethrow_exception(ahead_error_);
  }
  const Reanchoring odometry = Reanchor(input);
  geometry::Pose2 pose = odometry.pose;
  std::optional<matching::Matrix3> motion_covariance;
  bool heading_check_fired = false;
  if (laser_odometry_) {
    // No scan to match: the front end goes on with the wheels alone, as when a match fails (before
    // its first scan its frame is the wheel odometry's, and the filter takes the motion model's).
    if (const std::optional<LaserOdometryStep> step = laser_odometry_->AddOdometry(pose)) {
      heading_check_fired = step->engaged_now;
      if (step->engaged) {
        pose = step->filter_odometry;
        motion_covariance = step->increment_covariance;
      }
    }
  }
  StepOutcome outcome = filter_.ProcessOdometry(stamp, pose, motion_covariance);
  outcome.heading_check_fired = heading_check_fired;
  outcome.odometry_jump = odometry.jump;
  stamps_.push_back(stamp);
  odometry_.push_back(pose);
  // BetweenUpdates::kMatched: no scan to keep, so the frame keeps its spread pose (its interval's
  // smoothing still takes its odometry).
  if (filter_.options().trajectory.between_updates == BetweenUpdates::kMatched) match_offsets_.emplace_back();
  return outcome;
}

SlamSession::Reanchoring SlamSession::Reanchor(const geometry::Pose2& raw) {
  const std::optional<geometry::Pose2> previous = last_raw_odometry_;
  last_raw_odometry_ = raw;
  if (previous) {
    const double step = std::hypot(raw.x - previous->x, raw.y - previous->y);
    // Also catches the non-finite step of a sample at ±1e308.
    if (!(step <= kOdometryJumpLimit)) {
      // From here on offset ⊕ raw continues from the last frame's pose, as if it had not moved.
      // This frame gets that pose exactly (offset ⊕ raw would round at a raw value like 1e308).
      odometry_offset_ = geometry::Compose(*last_reanchored_, geometry::Inverse(raw));
      return {*last_reanchored_, step};
    }
  }
  last_reanchored_ = odometry_offset_ == geometry::Pose2{} ? raw : geometry::Compose(odometry_offset_, raw);
  return {*last_reanchored_, 0.0};
}

std::string SlamSession::OdometryJumpWarning(double metres, double stamp) {
  char line[200];
  std::snprintf(line, sizeof line,
                "the odometry jumps %.6g m between two scans (stamp %.6f), more than %.0f m: taken "
                "as a reset, the robot did not move",
                metres, stamp, kOdometryJumpLimit);
  return line;
}

std::vector<StampedFramePose> SlamSession::BestTrajectory() const {
  std::vector<StampedFramePose> poses;
  if (stamps_.empty()) return poses;
  const std::vector<TrajectoryPoint> corrected = filter_.BestTrajectory();
  poses.reserve(stamps_.size());
  std::size_t next = 0;
  // Before the first update (when the first frames' scans were dropped) the particles' start,
  // the identity, is at the first frame's odometry.
  geometry::Pose2 anchor_pose, anchor_odometry = odometry_.front();
  for (std::size_t frame = 0; frame < stamps_.size(); ++frame) {
    StampedFramePose pose{stamps_[frame], {}, false};
    if (next < corrected.size() && corrected[next].frame == frame) {
      anchor_pose = corrected[next].pose;
      anchor_odometry = odometry_[frame];
      pose.processed = true;
      ++next;
    }
    pose.pose = geometry::Compose(anchor_pose, geometry::Relative(anchor_odometry, odometry_[frame]));
    poses.push_back(pose);
  }
  const BetweenUpdates mode = filter_.options().trajectory.between_updates;
  if (mode == BetweenUpdates::kOdometry) return poses;
  const SlamOptions& options = filter_.options();
  for (std::size_t k = 0; k + 1 < corrected.size(); ++k) {
    const std::size_t first = corrected[k].frame, last = corrected[k + 1].frame;
    if (last - first < 2) continue;
    const auto spread = SpreadInterval(std::span(odometry_).subspan(first, last - first + 1), corrected[k].pose,
                                       &corrected[k + 1].pose, options.motion);
    for (std::size_t frame = first + 1; frame < last; ++frame) poses[frame].pose = spread[frame - first].mean;
  }
  if (mode != BetweenUpdates::kMatched) return poses;
  if (MatchesAgainstFinalMap()) {
    MatchAgainstFinalMap(corrected, poses);
    return poses;
  }

  // The intervals matched during the run keep their matched poses relative to the spread ones; the
  // last ones, which too few updates followed, are matched now.
  backend_.WaitBackground();
  std::vector<geometry::Pose2> offsets = match_offsets_;
  for (const std::vector<IntervalWork>& batch : in_flight_)
    for (const IntervalWork& work : batch) ApplyInterval(work, offsets);
  const std::size_t from = next_interval_ >= kMatchWindow ? next_interval_ - kMatchWindow : 0;
  for (std::size_t interval = next_interval_; interval < corrected.size(); ++interval) {
    IntervalWork work = PrepareInterval(interval, std::span(corrected).subspan(from), from);
    MatchInterval(work, [this](std::size_t count, const MatchingBackend::ForEachBody& body) {
      backend_.ForEach(count, body);
    });
    ApplyInterval(work, offsets);
  }
  for (std::size_t frame = 0; frame < poses.size(); ++frame)
    if (!poses[frame].processed) poses[frame].pose = geometry::Compose(poses[frame].pose, offsets[frame]);
  return poses;
}

bool SlamSession::MatchesAgainstFinalMap() const {
  const TrajectoryOptions& trajectory = filter_.options().trajectory;
  return trajectory.between_updates == BetweenUpdates::kMatched && trajectory.matched_final_map &&
         static_cast<bool>(final_scans_);
}

void SlamSession::MatchAgainstFinalMap(std::span<const TrajectoryPoint> corrected,
                                       std::vector<StampedFramePose>& poses) const {
  if (corrected.empty()) return;
  const SlamOptions& options = filter_.options();
  std::vector<geometry::Pose2> map_poses;
  std::vector<const geometry::LaserScan*> map_scans;
  for (std::size_t i = 0; i < corrected.size(); ++i) {
    map_poses.push_back(corrected[i].pose);
    map_scans.push_back(&processed_scans_[i]);
  }
  const grid::OccupancyGrid map = LocalMap(map_poses, map_scans, options.matcher, options.grid);
  const MotionModelOptions odometry_noise = SmoothingOdometryNoise(options);
  const double jitter = options.trajectory.matched_timing_noise ? StampJitter(stamps_) : 0.0;
  // Each interval on its own (its frames matched, then smoothed; it writes only its own frames'
  // poses), all of them in one ForEach: on the matching threads when the back end has them. One
  // ForEach per interval (~12 frames each on the Intel log) left a thread idle at the end of each.
  backend_.ForEach(corrected.size(), [&](std::size_t k) {
    const std::size_t first = corrected[k].frame;
    const bool open = k + 1 == corrected.size();
    const std::size_t last = open ? stamps_.size() - 1 : corrected[k + 1].frame;
    if (last - first < (open ? 1 : 2)) return;  // no frame between
    const std::span<const geometry::Pose2> odometry = std::span(odometry_).subspan(first, last - first + 1);
    std::vector<FrameMatch> matches;
    std::vector<matching::PoseGaussian> spread;
    for (std::size_t frame = first + 1; frame < last + (open ? 1 : 0); ++frame) {
      const geometry::LaserScan* scan = final_scans_(frame);
      if (!scan) continue;
      if (matches.empty()) {
        spread = SpreadInterval(odometry, corrected[k].pose, open ? nullptr : &corrected[k + 1].pose, options.motion);
        matches.resize(odometry.size());
      }
      matches[frame - first] = MatchBetweenUpdates(map, spread[frame - first].mean, *scan, options.matcher);
    }
    if (matches.empty()) return;
    const OdometryTiming timing = IntervalTiming(odometry, std::span(stamps_).subspan(first, last - first + 1), jitter);
    const std::vector<geometry::Pose2> smoothed =
        SmoothInterval(odometry, spread, matches, open, odometry_noise, timing);
    for (std::size_t index = 1; index < (open ? odometry.size() : odometry.size() - 1); ++index)
      poses[first + index].pose = smoothed[index];
  });
}

void SlamSession::MatchReadyIntervals() {
  if (in_flight_.size() >= kMaxBackgroundBatches) FinishBackground();
  const std::size_t updates = processed_frames_.size();
  std::vector<IntervalWork> batch;
  while (next_interval_ + kMatchWindow + 2 <= updates) {
    // The best particle's latest poses back to the interval's first map scan: few, whatever the
    // log's length.
    const std::size_t from = next_interval_ >= kMatchWindow ? next_interval_ - kMatchWindow : 0;
    std::vector<TrajectoryPoint> window;
    const TrajectoryNode* node = filter_.particles()[static_cast<std::size_t>(filter_.best_particle())].trajectory.get();
    for (std::size_t index = updates; index-- > from; node = node->parent()) window.push_back({node->frame(), node->pose()});
    std::reverse(window.begin(), window.end());
    batch.push_back(PrepareInterval(next_interval_, window, from));
    ++next_interval_;
    const std::size_t done = processed_frames_[next_interval_];
    while (!pending_.empty() && pending_.front().frame < done) pending_.pop_front();
  }
  if (batch.empty()) return;
  // The job touches only its batch (and the immutable options and processed scans) until
  // FinishBackground.
  std::vector<IntervalWork>* const work = &in_flight_.emplace_back(std::move(batch));
  backend_.Background([this, work](const MatchingBackend::ForEachFunction& for_each) {
    for (IntervalWork& interval : *work) MatchInterval(interval, for_each);
  });
}

void SlamSession::FinishBackground() {
  backend_.WaitBackground();
  for (const std::vector<IntervalWork>& batch : in_flight_)
    for (const IntervalWork& work : batch) ApplyInterval(work, match_offsets_);
  in_flight_.clear();
}

SlamSession::IntervalWork SlamSession::PrepareInterval(std::size_t interval, std::span<const TrajectoryPoint> window,
                                                       std::size_t window_first) const {
  assert(interval >= window_first && interval - window_first < window.size());
  const TrajectoryPoint& start = window[interval - window_first];
  const TrajectoryPoint* end = interval + 1 - window_first < window.size() ? &window[interval + 1 - window_first] : nullptr;
  IntervalWork work;
  work.first = start.frame;
  const std::size_t last = end ? end->frame : stamps_.size() - 1;
  work.start = start.pose;
  if (end) work.end = end->pose;
  work.odometry.assign(odometry_.begin() + static_cast<std::ptrdiff_t>(work.first),
                       odometry_.begin() + static_cast<std::ptrdiff_t>(last + 1));
  if (filter_.options().trajectory.matched_timing_noise) {
    const std::size_t recent = std::min(stamps_.size(), kJitterFrames);
    work.timing = IntervalTiming(work.odometry, std::span(stamps_).subspan(work.first, last - work.first + 1),
                                 StampJitter(std::span(stamps_).last(recent)));
  }
  for (const PendingScan& pending : pending_)
    if (pending.frame > work.first && pending.frame < last + (end ? 0 : 1)) work.frames.push_back(pending);
  if (work.frames.empty()) return work;
  // The processed scans around it: kMatchWindow before its start, kMatchWindow + 1 after.
  const std::size_t map_first = interval >= kMatchWindow ? interval - kMatchWindow : 0;
  const std::size_t map_end = std::min(window_first + window.size(), interval + kMatchWindow + 2);
  for (std::size_t k = std::max(map_first, window_first); k < map_end; ++k) {
    work.map_poses.push_back(window[k - window_first].pose);
    work.map_scans.push_back(&processed_scans_[k]);
  }
  return work;
}

void SlamSession::MatchInterval(IntervalWork& work, const MatchingBackend::ForEachFunction& for_each) const {
  if (work.frames.empty()) return;
  const SlamOptions& options = filter_.options();
  const std::size_t count = work.odometry.size();
  const auto spread = SpreadInterval(work.odometry, work.start, work.end ? &*work.end : nullptr, options.motion);
  const grid::OccupancyGrid local = LocalMap(work.map_poses, work.map_scans, options.matcher, options.grid);
  // Each frame on its own (on the matching threads when the back end has them), then all of them
  // with the odometry between them.
  std::vector<FrameMatch> matches(count);
  for_each(work.frames.size(), [&](std::size_t i) {
    const std::size_t index = work.frames[i].frame - work.first;
    matches[index] = MatchBetweenUpdates(local, spread[index].mean, work.frames[i].scan, options.matcher);
  });
  const MotionModelOptions odometry_noise = SmoothingOdometryNoise(options);
  const std::vector<geometry::Pose2> smoothed =
      SmoothInterval(work.odometry, spread, matches, !work.end, odometry_noise, work.timing);
  work.offsets.assign(count, geometry::Pose2{});
  for (std::size_t index = 1; index < (work.end ? count - 1 : count); ++index)
    work.offsets[index] = geometry::Relative(spread[index].mean, smoothed[index]);
}

void SlamSession::ApplyInterval(const IntervalWork& work, std::vector<geometry::Pose2>& offsets) {
  if (work.offsets.empty()) return;
  const std::size_t count = work.odometry.size();
  for (std::size_t index = 1; index < (work.end ? count - 1 : count); ++index)
    offsets[work.first + index] = work.offsets[index];
}

grid::OccupancyGrid SlamSession::BuildMap() const {
  const SlamOptions& options = filter_.options();
  grid::OccupancyGrid map(options.grid);
  const std::vector<TrajectoryPoint> corrected = filter_.BestTrajectory();
  assert(corrected.size() == processed_scans_.size());
  for (std::size_t i = 0; i < corrected.size(); ++i) {
    const matching::PreparedScan prepared = matching::PrepareScan(processed_scans_[i], options.matcher);
    matching::IntegrateScanWithFreeSpace(map, corrected[i].pose, prepared);
  }
  return map;
}

}  // namespace dgmap::filter
