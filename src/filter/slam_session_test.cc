#include "filter/slam_session.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <span>
#include <stdexcept>
#include <numbers>
#include <random>

#include "filter/threads_backend.h"
#include "testing/synthetic_room.h"

namespace dgmap::filter {
namespace {

// A drive around the synthetic room with its true poses: frames every 0.1 m, odometry that
// overstates translation by 4 % and turning by 6 % and wobbles by up to 0.6° per frame, so every
// update corrects a visible drift.
struct Drive {
  std::vector<geometry::SensorFrame> frames;
  std::vector<geometry::Pose2> truth;  // relative to the first frame, the filter's frame
};

Drive RoomDrive(int count) {
  const auto walls = testing::Room();
  Drive drive;
  const geometry::Pose2 start{-1.0, -0.5, 0.0};
  geometry::Pose2 truth = start, odometry = start;
  for (int i = 0; i < count; ++i) {
    if (i > 0) {
      const geometry::Pose2 step{0.1, 0.0, 2.0 * std::numbers::pi / 70.0};
      truth = geometry::Compose(truth, step);
      odometry = geometry::Compose(
          odometry, {step.x * 1.04, 0.0, step.theta * 1.06 + 0.01 * std::sin(1.3 * i)});
    }
    drive.frames.push_back({testing::SimulateScan(walls, truth, 181, 0.1 * i), odometry});
    drive.truth.push_back(geometry::Relative(start, truth));
  }
  return drive;
}

SlamOptions Options(BetweenUpdates mode) {
  SlamOptions options;
  options.filter.particles = 8;
  options.filter.seed = 3;
  options.grid = {.delta = 0.05, .xmin = -8, .ymin = -8, .xmax = 8, .ymax = 8};
  options.trajectory.between_updates = mode;
  return options;
}

std::vector<StampedFramePose> RunSession(const Drive& drive, BetweenUpdates mode) {
  InProcessBackend backend;
  SlamSession session(Options(mode), backend);
  for (const geometry::SensorFrame& frame : drive.frames) session.Add(frame);
  return session.BestTrajectory();
}

// The benchmark's kind of error: the relative motion between frames `gap` apart, estimated
// against true, averaged over every pair and as its worst case.
struct RelationErrors {
  double mean = 0.0;
  double largest = 0.0;
  double mean_rotation = 0.0;  // radians
};

RelationErrors Errors(const Drive& drive, const std::vector<StampedFramePose>& poses,
                      std::size_t gap) {
  RelationErrors errors;
  int pairs = 0;
  for (std::size_t i = gap; i < poses.size(); ++i) {
    const geometry::Pose2 estimated = geometry::Relative(poses[i - gap].pose, poses[i].pose);
    const geometry::Pose2 truth = geometry::Relative(drive.truth[i - gap], drive.truth[i]);
    const double error = std::hypot(estimated.x - truth.x, estimated.y - truth.y);
    errors.mean += error;
    errors.mean_rotation += std::abs(geometry::NormalizeAngle(estimated.theta - truth.theta));
    errors.largest = std::max(errors.largest, error);
    ++pairs;
  }
  errors.mean /= pairs;
  errors.mean_rotation /= pairs;
  return errors;
}

TEST(SlamSessionTrajectory, ModesAgreeOnProcessedFramesAndImproveTheFramesBetween) {
  const Drive drive = RoomDrive(150);
  const auto odometry = RunSession(drive, BetweenUpdates::kOdometry);
  const auto interpolated = RunSession(drive, BetweenUpdates::kInterpolated);
  const auto matched = RunSession(drive, BetweenUpdates::kMatched);
  ASSERT_EQ(odometry.size(), drive.frames.size());
  ASSERT_EQ(interpolated.size(), drive.frames.size());
  ASSERT_EQ(matched.size(), drive.frames.size());

  int processed = 0;
  std::size_t last_processed = 0;
  for (std::size_t i = 0; i < odometry.size(); ++i) {
    ASSERT_EQ(interpolated[i].processed, odometry[i].processed);
    ASSERT_EQ(matched[i].processed, odometry[i].processed);
    EXPECT_EQ(interpolated[i].stamp, drive.frames[i].scan.stamp);
    if (!odometry[i].processed) continue;
    // The filter is the same in every mode: the corrected poses are the same bits.
    EXPECT_EQ(interpolated[i].pose, odometry[i].pose) << i;
    EXPECT_EQ(matched[i].pose, odometry[i].pose) << i;
    ++processed;
    last_processed = i;
  }
  ASSERT_GE(processed, 10);
  ASSERT_LT(last_processed + 1, odometry.size());  // some frames follow the last update

  // Odometry mode is the rule: last corrected pose ⊕ odometry increment.
  std::size_t anchor = 0;
  for (std::size_t i = 0; i < odometry.size(); ++i) {
    if (odometry[i].processed) anchor = i;
    const geometry::Pose2 expected = geometry::Compose(
        odometry[anchor].pose,
        geometry::Relative(drive.frames[anchor].odometry, drive.frames[i].odometry));
    EXPECT_NEAR(odometry[i].pose.x, expected.x, 1e-12);
    EXPECT_NEAR(odometry[i].pose.y, expected.y, 1e-12);
  }
  // After the last update there is no later correction to spread: interpolated keeps the rule.
  for (std::size_t i = last_processed; i < odometry.size(); ++i)
    EXPECT_EQ(interpolated[i].pose, odometry[i].pose);

  for (const std::size_t gap : {1, 4}) {
    const RelationErrors by_odometry = Errors(drive, odometry, gap);
    const RelationErrors by_interpolation = Errors(drive, interpolated, gap);
    const RelationErrors by_matching = Errors(drive, matched, gap);
    std::printf(
        "frames %zu apart: mean (largest) error: odometry %.4f (%.4f) m, interpolated %.4f (%.4f) "
        "m, "
        "matched %.4f (%.4f) m\n",
        gap, by_odometry.mean, by_odometry.largest, by_interpolation.mean, by_interpolation.largest,
        by_matching.mean, by_matching.largest);
    std::printf(
        "frames %zu apart: mean rotation error: odometry %.3f°, interpolated %.3f°, matched "
        "%.3f°\n",
        gap, by_odometry.mean_rotation * 180 / std::numbers::pi,
        by_interpolation.mean_rotation * 180 / std::numbers::pi,
        by_matching.mean_rotation * 180 / std::numbers::pi);
    EXPECT_LT(by_interpolation.mean, 0.7 * by_odometry.mean) << gap;
    // The jump at each update, which spreading removes and matching shrinks.
    EXPECT_LT(by_interpolation.largest, 0.7 * by_odometry.largest) << gap;
    EXPECT_LT(by_matching.largest, by_odometry.largest) << gap;
    // The heading is what matching pins down: the odometry's wobble cannot be interpolated away.
    EXPECT_LT(by_matching.mean_rotation, 0.6 * by_interpolation.mean_rotation) << gap;
    EXPECT_LT(by_interpolation.mean_rotation, 0.7 * by_odometry.mean_rotation) << gap;
    // From one frame to the next this odometry is smoother than GMapping's matcher (whose map
    // holds mean hit points about a cell apart); over a few frames its drift shows.
    if (gap > 1) {
      EXPECT_LT(by_matching.mean, 0.7 * by_odometry.mean) << gap;
    }
  }
}

// matched_odometry_noise weighs the odometry in kMatched's smoothing: the filter (the processed
// frames) stays the same bits and the frames between move. This drive's odometry wobbles by up to
// 0.6° a frame, within the motion model's stt · dθ (about 1°): trusting it less than the model
// says makes the headings worse, as in the simulator (docs/ACCURACY-ANALYSIS.md).
TEST(SlamSessionTrajectory, MatchedOdometryNoiseMovesOnlyTheFramesBetweenUpdates) {
  const Drive drive = RoomDrive(150);
  const auto run = [&](double noise) {
    SlamOptions options = Options(BetweenUpdates::kMatched);
    options.trajectory.matched_odometry_noise = noise;
    InProcessBackend backend;
    SlamSession session(options, backend);
    for (const geometry::SensorFrame& frame : drive.frames) session.Add(frame);
    return session.BestTrajectory();
  };
  const auto model = run(1.0), looser = run(4.0);
  ASSERT_EQ(model.size(), looser.size());
  int moved = 0;
  for (std::size_t i = 0; i < model.size(); ++i) {
    ASSERT_EQ(model[i].processed, looser[i].processed);
    if (model[i].processed) EXPECT_EQ(model[i].pose, looser[i].pose) << i;
    else moved += !(model[i].pose == looser[i].pose);
  }
  EXPECT_GT(moved, 50);
  const RelationErrors by_model = Errors(drive, model, 1), by_looser = Errors(drive, looser, 1);
  std::printf("frames 1 apart: mean rotation error at noise 1: %.3f°, at 4: %.3f°\n",
              by_model.mean_rotation * 180 / std::numbers::pi,
              by_looser.mean_rotation * 180 / std::numbers::pi);
  EXPECT_GT(by_looser.mean_rotation, by_model.mean_rotation);
}

TEST(SlamSessionTrajectory, SameInputSameBitsInEveryMode) {
  const Drive drive = RoomDrive(60);
  for (const BetweenUpdates mode :
       {BetweenUpdates::kOdometry, BetweenUpdates::kInterpolated, BetweenUpdates::kMatched}) {
    const auto first = RunSession(drive, mode);
    const auto second = RunSession(drive, mode);
    ASSERT_EQ(first.size(), second.size());
    for (std::size_t i = 0; i < first.size(); ++i) EXPECT_EQ(first[i].pose, second[i].pose);
  }
}

// The in-process back end, with ForEach running its indexes backwards: another order, as threads
// would take them.
class BackwardsBackend final : public MatchingBackend {
 public:
  void Start(int count, const matching::MatcherOptions& matcher, const grid::GridOptions& grid) override {
    inner_.Start(count, matcher, grid);
  }
  std::vector<matching::MatchResult> ProcessParticles(const ScanStep& step,
                                                      std::span<const ParticleWork> work) override {
    return inner_.ProcessParticles(step, work);
  }
  void Resample(std::span<const int> parents) override { inner_.Resample(parents); }
  const grid::OccupancyGrid& Map(int slot) override { return inner_.Map(slot); }
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body) override {
    for (std::size_t i = count; i-- > 0;) body(i);
    calls += count;
  }
  std::size_t calls = 0;

 private:
  InProcessBackend inner_;
};

TEST(SlamSessionTrajectory, MatchedPosesComeDuringTheRunFromABoundedWindowInAnyOrder) {
  std::vector<std::size_t> most_pending;
  std::vector<StampedFramePose> in_order;
  for (const int frames : {150, 300}) {
    const Drive drive = RoomDrive(frames);
    BackwardsBackend backend;
    SlamSession session(Options(BetweenUpdates::kMatched), backend);
    std::size_t pending = 0;
    for (const geometry::SensorFrame& frame : drive.frames) {
      session.Add(frame);
      pending = std::max(pending, session.pending_scans());
    }
    most_pending.push_back(pending);
    // Most frames were matched while the run went on, on the back end's threads.
    EXPECT_GT(backend.calls, static_cast<std::size_t>(frames) / 2);
    if (frames == 150) {
      const auto backwards = session.BestTrajectory();
      const auto forwards = RunSession(drive, BetweenUpdates::kMatched);
      ASSERT_EQ(backwards.size(), forwards.size());
      for (std::size_t i = 0; i < forwards.size(); ++i) EXPECT_EQ(backwards[i].pose, forwards[i].pose) << i;
    }
  }
  // The scans kept are those of the last few intervals, however long the drive.
  EXPECT_EQ(most_pending[0], most_pending[1]);
  EXPECT_LT(most_pending[1], 60u);
}

// An offline run that announces its frames ahead: the laser-odometry front end (the heading check,
// or laser_odometry itself) runs ahead of the filter on the matching threads, with the same bits as
// one thread that never announces; announced frames must then be added in order.
TEST(SlamSessionAnnounce, TheFrontEndRunsAheadOnTheThreadsWithTheSameBits) {
  const Drive drive = RoomDrive(150);
  for (const bool laser_odometry : {false, true}) {
    SlamOptions options = Options(BetweenUpdates::kMatched);
    options.laser_odometry.enabled = laser_odometry;
    InProcessBackend reference_backend;
    SlamSession reference(options, reference_backend);
    for (const geometry::SensorFrame& frame : drive.frames) reference.Add(frame);
    ThreadsBackend threads(2);
    ASSERT_TRUE(threads.ConcurrentBackground());
    SlamSession session(options, threads);
    // Up to 17 frames ahead, then one, and from frame 100 on none (Add announces each itself).
    std::size_t announced = 0;
    for (std::size_t i = 0; i < drive.frames.size(); ++i) {
      const std::size_t ahead = i < 60 ? 1 + (i % 5) * 4 : i < 100 ? 1 : 0;
      for (; announced < std::min(drive.frames.size(), i + ahead); ++announced)
        session.Announce(drive.frames[announced]);
      announced = std::max(announced, i + 1);
      session.Add(drive.frames[i]);
    }
    const auto expected = reference.BestTrajectory();
    const auto got = session.BestTrajectory();
    ASSERT_EQ(got.size(), expected.size());
    for (std::size_t i = 0; i < got.size(); ++i)
      EXPECT_EQ(got[i].pose, expected[i].pose) << laser_odometry << " " << i;
  }
  // Out of order: a frame other than the announced one, or a dropped scan while frames wait.
  ThreadsBackend threads(2);
  SlamSession session(Options(BetweenUpdates::kMatched), threads);
  session.Announce(drive.frames[0]);
  session.Announce(drive.frames[1]);
  EXPECT_THROW(session.Add(drive.frames[1]), std::logic_error);
  EXPECT_THROW(session.AddOdometry(drive.frames[0].scan.stamp, drive.frames[0].odometry),
               std::logic_error);
  session.Add(drive.frames[0]);
  session.Add(drive.frames[1]);
  EXPECT_EQ(session.frames(), 2u);
}

// A corrupt odometry sample (one frame at 1e308 m, or 10 km away) and an odometry reset (every
// frame from one on shifted by 500 m) are dropped as jumps: the filter sees no motion for that
// frame, and the trajectory goes on where it was instead of following the bad value (which used to
// grow every particle's map to match and exhaust the memory).
TEST(SlamSessionOdometry, JumpsAreTakenAsNoMotion) {
  const Drive drive = RoomDrive(60);
  const auto clean = RunSession(drive, BetweenUpdates::kOdometry);
  const std::size_t bad = 31;
  for (const double offset : {1e308, 1e4}) {
    Drive glitch = drive;
    glitch.frames[bad].odometry.x += offset;
    InProcessBackend backend;
    SlamSession session(Options(BetweenUpdates::kOdometry), backend);
    std::vector<double> jumps;
    for (const geometry::SensorFrame& frame : glitch.frames)
      jumps.push_back(session.Add(frame).odometry_jump);
    for (std::size_t i = 0; i < jumps.size(); ++i) {
      if (i == bad || i == bad + 1) {
        EXPECT_GT(jumps[i], 0.99 * offset) << i;  // into the bad sample and back out of it
      } else {
        EXPECT_EQ(jumps[i], 0.0) << i;
      }
    }
    const auto poses = session.BestTrajectory();
    ASSERT_EQ(poses.size(), clean.size());
    // Frames bad and bad + 1 did not move; the rest moved as before: the end lies within the two
    // dropped steps (0.2 m) of the clean run's.
    EXPECT_EQ(poses[bad].pose, poses[bad - 1].pose);
    for (const StampedFramePose& pose : poses)
      EXPECT_LT(std::hypot(pose.pose.x, pose.pose.y), 10.0);
    EXPECT_LT(std::hypot(poses.back().pose.x - clean.back().pose.x,
                         poses.back().pose.y - clean.back().pose.y),
              0.3);
  }
  Drive reset = drive;
  for (std::size_t i = bad; i < reset.frames.size(); ++i) reset.frames[i].odometry.y -= 500.0;
  InProcessBackend backend;
  SlamSession session(Options(BetweenUpdates::kOdometry), backend);
  int jumps = 0;
  for (const geometry::SensorFrame& frame : reset.frames)
    jumps += session.Add(frame).odometry_jump > 0.0 ? 1 : 0;
  EXPECT_EQ(jumps, 1);
  const auto poses = session.BestTrajectory();
  EXPECT_LT(std::hypot(poses.back().pose.x - clean.back().pose.x,
                       poses.back().pose.y - clean.back().pose.y),
            0.3);
}

// Steps up to the limit are motion, as the log says.
TEST(SlamSessionOdometry, StepsWithinTheLimitAreMotion) {
  Drive drive = RoomDrive(20);
  for (std::size_t i = 10; i < drive.frames.size(); ++i)
    drive.frames[i].odometry.x += 0.9 * SlamSession::kOdometryJumpLimit;
  InProcessBackend backend;
  SlamSession session(Options(BetweenUpdates::kOdometry), backend);
  for (const geometry::SensorFrame& frame : drive.frames)
    EXPECT_EQ(session.Add(frame).odometry_jump, 0.0);
  const auto poses = session.BestTrajectory();
  EXPECT_GT(std::hypot(poses.back().pose.x, poses.back().pose.y),
            0.8 * SlamSession::kOdometryJumpLimit);
}

// A real-time front end that falls behind drops scans but hands the filter their odometry
// (AddOdometry). A dropped scan the filter was not due to process changes nothing: the particles
// move by the same step with the same random numbers, so the run is the same bits.
TEST(SlamSessionDroppedScans, AScanThatWasNotDueChangesNothing) {
  const Drive drive = RoomDrive(80);
  for (const BetweenUpdates mode : {BetweenUpdates::kOdometry, BetweenUpdates::kMatched}) {
    const auto offline = RunSession(drive, mode);
    InProcessBackend backend;
    SlamSession session(Options(mode), backend);
    // Scans dropped in every other interval between two updates (the interval's index is odd).
    std::vector<bool> drops(offline.size(), false);
    for (std::size_t i = 0, interval = 0; i < offline.size(); ++i) {
      interval += offline[i].processed ? 1 : 0;
      drops[i] = !offline[i].processed && i % 3 == 1 && interval % 2 == 1;
    }
    int dropped = 0;
    for (std::size_t i = 0; i < drive.frames.size(); ++i) {
      const geometry::SensorFrame& frame = drive.frames[i];
      if (drops[i]) {
        const StepOutcome outcome = session.AddOdometry(frame.scan.stamp, frame.odometry);
        EXPECT_FALSE(outcome.processed);
        EXPECT_FALSE(outcome.update_due);
        ++dropped;
      } else {
        EXPECT_EQ(session.Add(frame).processed, offline[i].processed) << i;
      }
    }
    ASSERT_GT(dropped, 10);
    const auto poses = session.BestTrajectory();
    ASSERT_EQ(poses.size(), offline.size());
    // Matched mode cannot match a frame without its scan, and it fuses each interval between two
    // updates as a whole (SmoothInterval): an interval with a dropped scan differs from the offline
    // one, a little; every other interval is the same bits.
    std::size_t same_intervals = 0, changed_intervals = 0;
    for (std::size_t first = 0; first < poses.size();) {
      std::size_t last = first + 1;
      while (last < poses.size() && !offline[last].processed) ++last;
      bool drop = false;
      for (std::size_t i = first + 1; i < last; ++i) drop = drop || drops[i];
      for (std::size_t i = first; i < std::min(last, poses.size()); ++i) {
        EXPECT_EQ(poses[i].stamp, offline[i].stamp);
        if (mode == BetweenUpdates::kOdometry || !drop || offline[i].processed) {
          EXPECT_EQ(poses[i].pose, offline[i].pose) << i;
        } else {
          EXPECT_LT(std::hypot(poses[i].pose.x - offline[i].pose.x, poses[i].pose.y - offline[i].pose.y), 0.05)
              << i;
        }
      }
      (drop ? changed_intervals : same_intervals) += 1;
      first = last;
    }
    EXPECT_GT(same_intervals, 0u);
    EXPECT_GT(changed_intervals, 0u);
  }
}

// A dropped scan the filter was due for: the update waits for the next scan, which is processed
// instead; every frame still gets a pose.
TEST(SlamSessionDroppedScans, ADueUpdateWaitsForTheNextScan) {
  const Drive drive = RoomDrive(60);
  const auto offline = RunSession(drive, BetweenUpdates::kOdometry);
  std::size_t due = 0;
  for (std::size_t i = 1; i < offline.size() && due == 0; ++i)
    if (offline[i].processed) due = i;
  ASSERT_GT(due, 0u);
  InProcessBackend backend;
  SlamSession session(Options(BetweenUpdates::kOdometry), backend);
  for (std::size_t i = 0; i < drive.frames.size(); ++i) {
    const geometry::SensorFrame& frame = drive.frames[i];
    if (i == due) {
      const StepOutcome outcome = session.AddOdometry(frame.scan.stamp, frame.odometry);
      EXPECT_TRUE(outcome.update_due);
      EXPECT_FALSE(outcome.processed);
    } else if (i == due + 1) {
      EXPECT_TRUE(session.Add(frame).processed);
    } else {
      session.Add(frame);
    }
  }
  const auto poses = session.BestTrajectory();
  ASSERT_EQ(poses.size(), drive.frames.size());
  EXPECT_FALSE(poses[due].processed);
  EXPECT_TRUE(poses[due + 1].processed);
  // The first update before: untouched.
  for (std::size_t i = 0; i < due; ++i) EXPECT_EQ(poses[i].pose, offline[i].pose) << i;
}

// When the very first scans are dropped, the frames before the first update lie at their odometry
// relative to the first frame (the particles' start).
TEST(SlamSessionDroppedScans, FramesBeforeTheFirstUpdateFollowTheOdometry) {
  const Drive drive = RoomDrive(20);
  InProcessBackend backend;
  SlamSession session(Options(BetweenUpdates::kOdometry), backend);
  for (std::size_t i = 0; i < 3; ++i)
    EXPECT_TRUE(
        session.AddOdometry(drive.frames[i].scan.stamp, drive.frames[i].odometry).update_due);
  for (std::size_t i = 3; i < drive.frames.size(); ++i) session.Add(drive.frames[i]);
  EXPECT_EQ(session.filter().frames_seen(), drive.frames.size());
  const auto poses = session.BestTrajectory();
  ASSERT_EQ(poses.size(), drive.frames.size());
  for (std::size_t i = 0; i < 3; ++i) {
    const geometry::Pose2 expected =
        geometry::Relative(drive.frames[0].odometry, drive.frames[i].odometry);
    EXPECT_NEAR(poses[i].pose.x, expected.x, 1e-12) << i;
    EXPECT_NEAR(poses[i].pose.y, expected.y, 1e-12) << i;
    EXPECT_NEAR(poses[i].pose.theta, expected.theta, 1e-12) << i;
  }
  EXPECT_TRUE(poses[3].processed);
}

// The stamps' jitter of a sensor that samples at a fixed rate: 0 for a regular stream, the
// stamps' error spread for a jittered one, and the long gaps of dropped samples do not inflate it.
TEST(OdometryTiming, StampJitterIsTheStampsErrorSpread) {
  std::vector<double> regular;
  for (int i = 0; i < 500; ++i) regular.push_back(100.0 + 0.05 * i);
  EXPECT_EQ(StampJitter(regular), 0.0);
  EXPECT_EQ(StampJitter(std::span(regular).first(2)), 0.0);
  std::mt19937 random(7);
  std::normal_distribution<double> error(0.0, 0.01);
  std::vector<double> jittered;
  for (int i = 0; i < 4000; ++i) {
    if (i % 10 == 3) continue;  // every tenth sample dropped: a gap of two periods
    jittered.push_back(0.1 * i + error(random));
  }
  const double jitter = StampJitter(jittered);
  EXPECT_GT(jitter, 0.008);
  EXPECT_LT(jitter, 0.012);
  // The interval's mean speed and turn rate: 1 m and 0.5 rad in 2 s.
  const std::vector<geometry::Pose2> odometry = {{0, 0, 0}, {0.5, 0, 0.25}, {0.5 + 0.5 * std::cos(0.25), 0.5 * std::sin(0.25), 0.5}};
  const std::vector<double> stamps = {10.0, 11.0, 12.0};
  const OdometryTiming timing = IntervalTiming(odometry, stamps, 0.03);
  EXPECT_EQ(timing.jitter, 0.03);
  EXPECT_NEAR(timing.speed, 0.5, 1e-9);
  EXPECT_NEAR(timing.turn_rate, 0.25, 1e-9);
  EXPECT_EQ(IntervalTiming(odometry, stamps, 0.0).jitter, 0.0);
}

// The timing term loosens the odometry in the smoothing: a frame follows its match further, and
// without jitter the smoothing is the motion model's, bit for bit.
TEST(OdometryTiming, JitterLetsTheFramesFollowTheirMatches) {
  MotionModelOptions motion;
  std::vector<geometry::Pose2> odometry;
  for (int i = 0; i <= 10; ++i) odometry.push_back({0.1 * i, 0.0, 0.0});
  const geometry::Pose2 to = odometry.back();
  const auto spread = SpreadInterval(odometry, odometry.front(), &to, motion);
  std::vector<FrameMatch> matches(odometry.size());
  for (std::size_t i = 1; i + 1 < odometry.size(); ++i) {
    matches[i].pose = spread[i].mean;
    matches[i].information = matching::Diagonal(1e4, 1e4, 1e5);
  }
  matches[5].pose.y += 0.02;  // one frame's scan says it is 2 cm to the side
  const auto plain = SmoothInterval(odometry, spread, matches, false, motion);
  const auto none = SmoothInterval(odometry, spread, matches, false, motion, {0.0, 0.5, 0.2});
  const auto jittered = SmoothInterval(odometry, spread, matches, false, motion, {0.05, 0.5, 0.2});
  for (std::size_t i = 0; i < plain.size(); ++i) EXPECT_EQ(none[i], plain[i]) << i;
  EXPECT_GT(plain[5].y, 0.0);
  EXPECT_GT(jittered[5].y, plain[5].y + 0.002);
  EXPECT_LT(jittered[5].y, 0.02 + 1e-9);
}

// matched_final_map with the caller's scans: the frames between updates are matched after the
// run against the final map; the filter is the same bits, no scan is kept during the run, any
// order of the matching gives the same bits, and the frames between are better than the
// interpolated ones. Without a ScanSource the option changes nothing (the window, bit for bit).
TEST(SlamSessionTrajectory, MatchedAgainstTheFinalMapFromTheCallersScans) {
  const Drive drive = RoomDrive(150);
  SlamOptions options = Options(BetweenUpdates::kMatched);
  options.trajectory.matched_final_map = true;
  const auto scans = [&drive](std::uint64_t frame) -> const geometry::LaserScan* {
    return frame < drive.frames.size() ? &drive.frames[frame].scan : nullptr;
  };
  const auto run = [&](MatchingBackend& backend, SlamSession::ScanSource source) {
    SlamSession session(options, backend, std::move(source));
    std::size_t pending = 0;
    for (const geometry::SensorFrame& frame : drive.frames) {
      session.Add(frame);
      pending = std::max(pending, session.pending_scans());
    }
    if (session.pending_scans() == 0 && pending == 0) return std::make_pair(session.BestTrajectory(), true);
    return std::make_pair(session.BestTrajectory(), false);
  };
  InProcessBackend forwards_backend;
  BackwardsBackend backwards_backend;
  const auto [final_map, kept_none] = run(forwards_backend, scans);
  const auto [backwards, kept_none_backwards] = run(backwards_backend, scans);
  InProcessBackend plain_backend;
  const auto [no_source, kept_none_without] = run(plain_backend, {});
  EXPECT_TRUE(kept_none);
  EXPECT_TRUE(kept_none_backwards);
  EXPECT_FALSE(kept_none_without);  // without the caller's scans, the window keeps its own
  // The final matching ran on the back end's ForEach, one index per interval (an update and the
  // frames after it), in reverse order here.
  const auto updates = static_cast<std::size_t>(
      std::count_if(final_map.begin(), final_map.end(), [](const StampedFramePose& p) { return p.processed; }));
  EXPECT_GT(updates, 10u);
  EXPECT_EQ(backwards_backend.calls, updates);
  const auto window = RunSession(drive, BetweenUpdates::kMatched);
  const auto interpolated = RunSession(drive, BetweenUpdates::kInterpolated);
  ASSERT_EQ(final_map.size(), window.size());
  int moved = 0;
  for (std::size_t i = 0; i < window.size(); ++i) {
    EXPECT_EQ(no_source[i].pose, window[i].pose) << i;
    EXPECT_EQ(backwards[i].pose, final_map[i].pose) << i;
    ASSERT_EQ(final_map[i].processed, window[i].processed);
    if (window[i].processed) EXPECT_EQ(final_map[i].pose, window[i].pose) << i;
    else moved += !(final_map[i].pose == window[i].pose);
  }
  EXPECT_GT(moved, 50);
  const RelationErrors by_final = Errors(drive, final_map, 4), by_window = Errors(drive, window, 4),
                       by_interpolation = Errors(drive, interpolated, 4);
  std::printf("frames 4 apart: mean error final map %.4f m / %.3f°, window %.4f m / %.3f°, interpolated %.4f m / %.3f°\n",
              by_final.mean, by_final.mean_rotation * 180 / std::numbers::pi, by_window.mean,
              by_window.mean_rotation * 180 / std::numbers::pi, by_interpolation.mean,
              by_interpolation.mean_rotation * 180 / std::numbers::pi);
  EXPECT_LT(by_final.mean_rotation, 0.6 * by_interpolation.mean_rotation);
  EXPECT_LT(by_final.mean, by_interpolation.mean);
}

}  // namespace
}  // namespace dgmap::filter
