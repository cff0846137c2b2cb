#pragma once
// ZeroMQ helpers shared by the worker and the main robot's back ends: sockets with the options
// every socket here needs, sending an Envelope, receiving with a timeout (an empty optional for
// "nothing yet", cppzmq style), and the process clocks that workers report.

#include <chrono>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "transport/messages.h"
#include "transport/link.h"
#include "transport/wire_codec.h"

namespace dgmap::transport {

// LINGER 0 (a closed socket never blocks the process), ZMQ_MAXMSGSIZE from the limits (a peer
// cannot make us allocate more), high-water marks far above one step's traffic.
zmq::socket_t OpenSocket(zmq::context_t& context, zmq::socket_type type,
                         const DecodeLimits& limits);

// zmq::poll that reports an interrupted wait (EINTR) as "nothing ready" instead of throwing.
int Poll(zmq::pollitem_t* items, std::size_t count, std::chrono::milliseconds timeout);

// Sends one frame without blocking; false if it cannot go now (no peer, or the queue is full).
bool SendFrame(zmq::socket_t& socket, std::string_view bytes, bool more = false);

// Receives every part of one message, waiting at most `timeout`; nothing on timeout.
std::optional<std::vector<zmq::message_t>> ReceiveParts(zmq::socket_t& socket,
                                                        std::chrono::milliseconds timeout);

// Receives every part of one message if one is there now.
std::optional<std::vector<zmq::message_t>> ReceiveNow(zmq::socket_t& socket);


// User + system CPU time of this process, and the time since it started (what workers report).
double ProcessCpuSeconds();
double ProcessWallSeconds();



}  // namespace dgmap::transport
