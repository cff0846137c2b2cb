// The worker's budgets (docs/SECURITY.md, "Budgets") on an in-process WorkerServer: past the
// sessions, runs, queued-work or map budget a StartPackage or WorkPackage is answered Busy (naming
// its sequence), what a message would make is reserved before it is made, the Stateless last
// maps are dropped before work is refused, and what is given back can be used again.

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "grid/patch_pool.h"
#include "testing/synthetic_room.h"
#include "testing/transport_support.h"
#include "transport/worker_server.h"

namespace dgmap::transport {
namespace {

using std::chrono::milliseconds;

// A WorkerServer serving on its own thread, and a DEALER talking to it.
class Served {
 public:
  explicit Served(WorkerOptions options) : server_(WithLoopback(std::move(options))) {
    thread_ = std::thread([this] { server_.Serve(stop_); });
    dealer_.connect(server_.endpoint());
  }
  ~Served() {
    stop_ = true;
    thread_.join();
  }

  // Sends `envelope` as run `run` with sequence `sequence`; the answer within 5 s, if any.
  std::optional<wire::Envelope> Ask(wire::Envelope envelope, std::uint64_t run,
                                    std::uint64_t sequence) {
    Send(std::move(envelope), run, sequence);
    return Answer(run);
  }
  void Send(wire::Envelope envelope, std::uint64_t run, std::uint64_t sequence) {
    envelope.set_protocol_version(kProtocolVersion);
    envelope.set_run_id(run);
    envelope.set_sequence(sequence);
    test::SendBytes(dealer_, envelope.SerializeAsString());
  }
  std::optional<wire::Envelope> Answer(std::uint64_t run) {
    const auto parts = test::ReceiveParts(dealer_, milliseconds(5000));
    if (parts.size() != 1) return std::nullopt;
    return test::Decoded(parts.front(), run);
  }

 private:
  static WorkerOptions WithLoopback(WorkerOptions options) {
    options.endpoint = "tcp://127.0.0.1:*";
    return options;
  }
  WorkerServer server_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  zmq::context_t context_;
  zmq::socket_t dealer_ = test::Socket(context_, zmq::socket_type::dealer);
};

wire::Envelope Start() {
  wire::Envelope envelope;
  wire::StartPackage& start = *envelope.mutable_start_package();
  start.set_particle_count(2);
  SetOptions(start, {}, {});
  start.set_broadcast_port(9);  // nobody there: the session's links just keep trying
  start.set_reply_port(9);
  return envelope;
}

// A package for one slot whose map is `patches` patches in a row, all sent along, or (base) the
// map this worker made for the slot at step base - 1.
wire::Envelope Package(int patches, std::uint64_t base = 0) {
  wire::Envelope envelope;
  wire::WorkPackage& package = *envelope.mutable_work_package();
  package.set_step(base == 0 ? 4 : base);  // a base names a step before this one
  package.add_slot(0);
  for (int i = 0; i < 3; ++i) package.add_predicted(0.0);
  *package.mutable_scan() = ToProto(dgmap::testing::RoomTour(1).front().scan);
  SetOptions(package, {}, {});
  PatchBundle bundle;
  bundle.maps.resize(1);
  for (int px = 0; px < patches && base == 0; ++px) {
    bundle.maps[0].push_back({2, 0, px, 100});
    bundle.contents.push_back({bundle.maps[0].back(), false, {{7, grid::Cell{1, 1, 1, 1}}}});
  }
  package.set_patches(CompressBundle(bundle));
  package.add_base(base);
  return envelope;
}

bool IsBusy(const std::optional<wire::Envelope>& answer, std::uint64_t sequence) {
  return answer && answer->has_busy() && answer->busy().request() == sequence;
}

TEST(WorkerBudgets, SessionsAndRunsPastTheirBudgetAreBusyUntilOneEnds) {
  WorkerOptions options = WorkerOptions{};
  options.security = security::LinkSecurity::Insecure();
  options.budgets.sessions_per_peer = 1;
  options.budgets.runs_per_peer = 2;
  Served worker(options);
  auto answer = worker.Ask(Start(), 1, 11);
  ASSERT_TRUE(answer && answer->has_pong());
  EXPECT_TRUE(answer->pong().in_session());
  EXPECT_TRUE(IsBusy(worker.Ask(Start(), 2, 12), 12)) << "a second session";
  answer = worker.Ask(Start(), 1, 13);  // the same run again: replaces its session
  ASSERT_TRUE(answer && answer->has_pong());
  EXPECT_TRUE(answer->pong().in_session());
  answer = worker.Ask(Package(0, 4), 3, 14);  // a second run
  ASSERT_TRUE(answer && answer->has_missing_patches()) << "its base map is not here";
  EXPECT_TRUE(IsBusy(worker.Ask(Package(0, 4), 4, 15), 15)) << "a third run";
  wire::Envelope end;
  end.mutable_end_session();
  worker.Send(end, 1, 16);
  answer = worker.Ask(Start(), 2, 17);
  ASSERT_TRUE(answer && answer->has_pong()) << "run 1 ended: room for run 2";
  EXPECT_TRUE(answer->pong().in_session());
  EXPECT_EQ(answer->pong().sessions(), 1u);
  EXPECT_EQ(answer->pong().runs(), 2u);
}

// One matching thread (the I/O thread, between polls), room for one queued package: of a burst,
// those that find the queue full are Busy, and every one is answered.
TEST(WorkerBudgets, AFullQueueAnswersBusyAndEveryPackageIsAnswered) {
  WorkerOptions options = WorkerOptions{};
  options.security = security::LinkSecurity::Insecure();
  options.budgets.queued_per_peer = 1;
  Served worker(options);
  constexpr int kBurst = 40;
  for (int i = 0; i < kBurst; ++i) worker.Send(Package(0, 4), 5, 100 + i);
  int busy = 0, answered = 0;
  for (int i = 0; i < kBurst; ++i) {
    const auto answer = worker.Answer(5);
    ASSERT_TRUE(answer) << "answer " << i;
    busy += answer->has_busy() ? 1 : 0;
    answered += answer->has_missing_patches() ? 1 : 0;
  }
  EXPECT_GT(busy, 0);
  EXPECT_GT(answered, 0);
  EXPECT_EQ(busy + answered, kBurst);
}

// Room for 150 patches: a package that would make 200 (more than half the budget) is Busy before
// it makes one; a second run's package that does not fit beside the first's last map makes the
// worker drop that map (a cache) instead, which the first run then finds missing.
TEST(WorkerBudgets, PatchesAreReservedBeforeTheyAreMadeAndLastMapsGoFirst) {
  WorkerOptions options = WorkerOptions{};
  options.security = security::LinkSecurity::Insecure();
  options.cache_bytes = 0;
  const auto baseline = static_cast<std::size_t>(std::max<std::int64_t>(grid::LivePatches(), 0));
  options.budgets.map_bytes = (baseline + 150) * sizeof(grid::Patch) + (1 << 16);
  Served worker(options);
  EXPECT_TRUE(IsBusy(worker.Ask(Package(200), 6, 21), 21));
  auto answer = worker.Ask(Package(70), 7, 22);
  ASSERT_TRUE(answer && answer->has_work_reply());
  answer = worker.Ask(Package(70), 8, 23);
  ASSERT_TRUE(answer && answer->has_work_reply()) << "run 7's last map made room";
  answer = worker.Ask(Package(0, 5), 7, 24);  // "the map you made at step 4"
  ASSERT_TRUE(answer && answer->has_missing_patches());
  EXPECT_EQ(answer->missing_patches().need_table_size(), 1);
  answer = worker.Ask(Package(0, 5), 8, 25);
  EXPECT_TRUE(answer && answer->has_work_reply()) << "run 8's is still there";
}

}  // namespace
}  // namespace dgmap::transport
