#include "transport/sockets.h"

#include <malloc.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cerrno>
#include <random>

namespace dgmap::transport {

zmq::socket_t OpenSocket(zmq::context_t& context, zmq::socket_type type,
                         const DecodeLimits& limits) {
  zmq::socket_t socket(context, type);
  socket.set(zmq::sockopt::linger, 0);
  socket.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(limits.max_message_bytes));
  socket.set(zmq::sockopt::sndhwm, 100000);
  socket.set(zmq::sockopt::rcvhwm, 100000);
  // Reconnect quickly to a worker that restarts, but do not hammer a dead address.
  socket.set(zmq::sockopt::reconnect_ivl, 100);
  socket.set(zmq::sockopt::reconnect_ivl_max, 500);
  return socket;
}

int Poll(zmq::pollitem_t* items, std::size_t count, std::chrono::milliseconds timeout) {
  try {
    return zmq::poll(items, count, timeout);
  } catch (const zmq::error_t& error) {
    if (error.num() == EINTR)
      return 0;  // a signal (SIGINT, SIGTERM, SIGCHLD…): the caller looks again
    throw;
  }
}

bool SendFrame(zmq::socket_t& socket, std::string_view bytes, bool more) {
  zmq::send_flags flags = zmq::send_flags::dontwait;
  if (more) flags = flags | zmq::send_flags::sndmore;
  try {
    return socket.send(zmq::const_buffer(bytes.data(), bytes.size()), flags).has_value();
  } catch (const zmq::error_t&) {
    return false;  // EHOSTUNREACH and the like: the peer is gone
  }
}

std::optional<std::vector<zmq::message_t>> ReceiveParts(zmq::socket_t& socket,
                                                        std::chrono::milliseconds timeout) {
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (Poll(&item, 1, timeout) <= 0) return std::nullopt;
  return ReceiveNow(socket);
}

std::optional<std::vector<zmq::message_t>> ReceiveNow(zmq::socket_t& socket) {
  std::vector<zmq::message_t> parts;
  try {
    if (!zmq::recv_multipart(socket, std::back_inserter(parts), zmq::recv_flags::dontwait))
      return std::nullopt;
  } catch (const zmq::error_t& error) {
    if (error.num() == EINTR) return std::nullopt;
    throw;
  }
  return parts;
}


double ProcessCpuSeconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

double ProcessWallSeconds() {
  static const auto start = std::chrono::steady_clock::now();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}



}  // namespace dgmap::transport
