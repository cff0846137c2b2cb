#pragma once
// A user-space TCP relay for fault tests that need no root and no netem (this project's kernels
// have no sch_netem): it listens on 127.0.0.1, forwards every accepted connection to `target`, and
// delays every chunk it forwards by D ± J (uniform, from a seeded generator; chunks keep their
// order, so a chunk waits at least as long as the one before it). It can hold everything (Pause:
// the link looks cut, both ways, while the TCP connections stay up) and go on (Resume: what was
// held goes out at once, in order), and drop
// every connection (CutConnections: both ends see a reset). Memory is bounded: at most
// `max_queued_bytes` wait per direction of a connection; beyond that the relay stops reading from
// that side, so TCP's flow control slows the sender as a slow link would.
//
//   TcpRelay relay("127.0.0.1", worker_port, {.delay = 300ms, .jitter = 100ms});
//   ... connect to relay.endpoint() instead of the worker ...

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace dgmap::testing {

struct RelayImpairment {
  std::chrono::milliseconds delay{0};
  std::chrono::milliseconds jitter{0};  // ± around the delay; at most the delay
  std::uint64_t seed = 1;
  std::size_t max_queued_bytes = std::size_t{8} << 20;
  std::size_t capture_bytes = 0;  // keep the first this many bytes relayed (both ways): Captured()
};

class TcpRelay {
 public:
  // Starts listening at once (on a free port) and relays on its own thread. Throws
  // std::runtime_error when it cannot listen or `jitter` exceeds `delay`.
  TcpRelay(std::string target_host, int target_port, RelayImpairment impairment = {});
  ~TcpRelay();  // closes every connection and stops the thread
  TcpRelay(const TcpRelay&) = delete;
  TcpRelay& operator=(const TcpRelay&) = delete;

  int port() const;
  std::string endpoint() const;  // tcp://127.0.0.1:PORT

  void Pause();           // hold every byte (new ones queue, up to the bound)
  void Resume();          // forward again
  void CutConnections();  // closes every relayed connection (new ones are accepted)
  void SetImpairment(std::chrono::milliseconds delay, std::chrono::milliseconds jitter);

  struct Counters {
    std::uint64_t connections = 0;
    std::uint64_t bytes_forwarded = 0;
    std::size_t peak_queued_bytes = 0;                     // in one direction of one connection
    std::chrono::milliseconds min_delay{0}, max_delay{0};  // of the chunks forwarded
  };
  Counters counters() const;
  std::string Captured() const;  // what a packet capture on the link would hold (bounded)

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace dgmap::testing
