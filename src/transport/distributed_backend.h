#pragma once
// The distributed back ends (paper, Section III-B): the MatchingBackend interface with real
// workers behind it, and their traffic figures. Stateless (stateless_backend.cc): a work queue of
// particle slots, one requester per worker and local threads; each WorkPackage carries a map.
// Stateful (stateful_backend.cc): every worker holds its share of the particles and the main
// robot a full copy, the Particle Container; maps travel only after resampling. The protocols'
// decisions are in stateless.h and stateful.h, their messages in docs/PROTOCOL.md.

#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "filter/matching_backend.h"
#include "realtime/background_jobs.h"
#include "security/link_security.h"
#include "transport/codec.h"

namespace dgmap::transport {

// The security of a main robot's links: plaintext, or CURVE with this robot's key pair and each
// worker's public key (in endpoint order), which is also the allow-list of its CURVE servers.
struct MainSecurity {
  security::LinkSecurity links;
  std::vector<security::PublicKey> worker_keys;  // CURVE: one per endpoint
  // Throws std::invalid_argument unless plaintext or one key per endpoint.
  void Check(std::size_t endpoints) const;
};

struct StatelessOptions {
  std::vector<std::string> endpoints;  // workers (tcp://HOST:PORT)
  MainSecurity security;
  int local_threads = 0;  // executors that match in this process (shared memory)
  std::chrono::milliseconds request_timeout{2000};
  std::chrono::milliseconds retry_interval{250};  // a silent worker is pinged this often
  std::chrono::milliseconds heartbeat{1000};      // a live worker sent nothing this long: pinged
  std::chrono::milliseconds join_wait{1500};      // Start waits this long for first Pongs
  int pipeline_depth = 2;                         // requests a requester keeps at its worker
  int batch = 0;  // particles per WorkPackage at most (0: from N and the workers, 1 to 8)
  std::size_t pending_changes = 400;  // reply changes a map gathers before they are applied
  DecodeLimits limits;
  int full_map_sample_every = 128;  // every n-th WorkPackage measures a full map (accounting)
};

// What the Stateful coordinator (stateful.h) decides by.
struct StatefulPolicy {
  std::chrono::milliseconds resend_after{150};   // silent this long: resend over the control link
  std::chrono::milliseconds timeout{2000};       // silent this long: the worker is dead
  std::chrono::milliseconds ping_interval{250};  // absent and dead workers are pinged this often
  // A live worker sent nothing on its control link this long is pinged (0: never), so that its
  // session outlives scans that do not come (a robot standing still), but not this process.
  std::chrono::milliseconds heartbeat{1000};
  int rebalance_interval = 8;                    // syncs between "auto" split decisions
  std::vector<int> split;  // particles per worker in endpoint order, the rest local; empty: auto
  int local_threads = 0;   // the main robot's own share (and who rescues)
};

struct StatefulOptions : StatefulPolicy {
  std::vector<std::string> endpoints;  // workers (tcp://HOST:PORT)
  MainSecurity security;
  std::chrono::milliseconds join_wait{1500};  // Start waits this long for first Pongs
  DecodeLimits limits;
};

class DistributedBackend : public filter::MatchingBackend {
 public:
  virtual nlohmann::json AccountingJson() const = 0;  // stats.json["distributed"]
  virtual std::uint64_t run_id() const = 0;
  // Stateful: where the workers push their replies, on loopback (tests send garbage there).
  virtual std::string ReplyEndpoint() const { return {}; }

  // The main robot's between-update matching runs while the step's particles are out at the
  // workers, at idle priority (realtime/background_jobs.h), in order in the job's thread: the
  // local threads' queue holds the step's particles, which must not wait behind it.
  void Background(std::function<void(const ForEachFunction&)> job) override {
    background_.Run([this, job = std::move(job)] {
      job([this](std::size_t count, const ForEachBody& body) { MatchingBackend::ForEach(count, body); });
    });
  }
  void WaitBackground() override { background_.Wait(); }

 private:
  realtime::BackgroundJobs background_;
};

std::unique_ptr<DistributedBackend> MakeBackend(StatelessOptions options);
// Throws std::invalid_argument for a split that does not fit the workers (or, at Start, the
// particles).
std::unique_ptr<DistributedBackend> MakeBackend(StatefulOptions options);

}  // namespace dgmap::transport
