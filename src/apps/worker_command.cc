// `dgmap worker --endpoint tcp://HOST:PORT (--secret-key FILE --allow-keys DIR | --insecure)
// [--threads T]`: a helping robot's matching service for
// both architectures. It runs until SIGINT/SIGTERM, serves any number of main robots, and can be
// started before or after them. Its first line on standard output is "dgmap worker: listening on
// ENDPOINT" (with the port resolved when PORT is *), which is how `--spawn-workers` finds it.

#include <signal.h>

#include <cstdio>
#include <memory>

#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "apps/process_setup.h"
#include "apps/stop_signals.h"
#include "security/link_security.h"
#include "transport/link.h"
#include "transport/worker_server.h"

namespace dgmap::apps {
namespace {

struct WorkerArguments {
  transport::WorkerOptions options;
  int cache_mb = 32;
  int maps_mb = 1024;
  int max_message_mb = 32;
  bool quiet = false;
  security::WorkerSecuritySettings security;
  int session_idle_seconds = 10;
  struct {
    int heartbeat_interval_ms = 1000;
    int heartbeat_timeout_ms = 5000;
  } liveness;
};

void Setup(CLI::App& program) {
  auto arguments = std::make_shared<WorkerArguments>();
  CLI::App* worker = program.add_subcommand(
      "worker", "serve scan matching to main robots (Stateless and Stateful)");
  worker
      ->add_option("--endpoint", arguments->options.endpoint,
                   "where to listen, e.g. tcp://*:5600 (port * : any free one)")
      ->required();
  worker->add_option("--threads", arguments->options.threads, "matching threads (default 1)")
      ->check(CLI::Range(1, 256));
  worker
      ->add_option("--cache-mb", arguments->cache_mb,
                   "map patches kept for main robots beyond those its maps hold (default 32 MB; "
                   "0: none, every patch a main robot believes here may have to be sent again)")
      ->check(CLI::Range(0, 1 << 20));
  worker
      ->add_option("--maps-mb", arguments->maps_mb,
                   "map patches and tables held for main robots in all, the patch cache's "
                   "included (default 1024 MB); past it, work is answered Busy")
      ->check(CLI::Range(1, 1 << 20));
  worker
      ->add_option("--max-message-mb", arguments->max_message_mb,
                   "larger messages are refused (default 32 MB)")
      ->check(CLI::Range(1, 2047));
  worker->add_flag("--quiet", arguments->quiet, "log warnings and errors only");
  worker
      ->add_option("--session-idle-s", arguments->session_idle_seconds,
                   "a main robot silent this long loses its session and cached maps here "
                   "(default 10 s), whatever its session is doing; a live one pings every "
                   "second (its --heartbeat-ms), also when it processes no scans")
      ->check(CLI::Range(1, 86400));
  worker
      ->add_option("--heartbeat-ms", arguments->liveness.heartbeat_interval_ms,
                   "ZeroMQ heartbeat interval of every link (default 1000 ms)")
      ->check(CLI::Range(100, 60000));
  worker
      ->add_option(
          "--heartbeat-timeout-ms", arguments->liveness.heartbeat_timeout_ms,
          "a peer silent this long (no heartbeat either) is disconnected (default 5000 ms)")
      ->check(CLI::Range(200, 600000));
  worker->add_option("--secret-key", arguments->security.secret_key,
                     "this worker's key file (NAME.key from dgmap keygen NAME)");
  worker->add_option("--allow-keys", arguments->security.allow_keys,
                     "directory of the public keys (.pub) of the main robots it serves");
  worker->add_flag("--insecure", arguments->security.insecure,
                   "plaintext without authentication: anyone who reaches the port may use it");
  worker->callback([arguments] {
    LogToStandardError(arguments->quiet ? spdlog::level::warn : spdlog::level::info);
    arguments->options.security = security::WorkerLinkSecurity(arguments->security);
    arguments->options.session_idle = std::chrono::seconds(arguments->session_idle_seconds);
    transport::LinkLiveness liveness;
    liveness.heartbeat_interval =
        std::chrono::milliseconds(arguments->liveness.heartbeat_interval_ms);
    liveness.heartbeat_timeout =
        std::chrono::milliseconds(arguments->liveness.heartbeat_timeout_ms);
    transport::Link::SetLiveness(liveness);
    if (!arguments->options.security.curve())
      spdlog::warn("{}", security::InsecureWarning("worker"));
    arguments->options.cache_bytes = static_cast<std::size_t>(arguments->cache_mb) << 20;
    arguments->options.budgets.map_bytes = static_cast<std::size_t>(arguments->maps_mb) << 20;
    arguments->options.limits.max_message_bytes =
        static_cast<std::size_t>(arguments->max_message_mb) << 20;
    signal(SIGPIPE, SIG_IGN);
    KeepFreedMemory();
    const StopSignals stop("dgmap worker");  // ends it within 1 s, busy or not
    transport::WorkerServer server(arguments->options);
    std::printf("dgmap worker: listening on %s\n", server.endpoint().c_str());
    std::fflush(stdout);
    spdlog::info("worker: {} matching thread(s), patch cache {} MB", arguments->options.threads,
                 arguments->cache_mb);
    server.Serve(StopSignals::flag());
    spdlog::info("worker: stopped");
  });
}

const CommandRegistration registration{"worker", Setup};

}  // namespace
}  // namespace dgmap::apps
