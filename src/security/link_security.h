#pragma once
// How a process's links are secured, parsed once at the program's edge (the command line, the ROS
// node's parameters) into one value that the transport's link layer takes: CURVE with this
// process's key pair and the peers it accepts, or plaintext because --insecure said so. Fail
// closed: a process that would talk to the network and was given neither keys nor --insecure is
// refused here (SecurityConfigError, saying how to make keys).
//
//   worker:      --secret-key FILE --allow-keys DIR     (DIR: the main robots' .pub files)
//   main robot:  --secret-key FILE --workers tcp://robot2:5600@robot2.pub,…
//   either:      --insecure                             (plaintext; says so at start)
//   main robot:  --spawn-workers K without keys makes throwaway keys for itself and the K workers.

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "security/curve_keys.h"

namespace dgmap::security {

// A missing, contradictory or unusable security setting; the message says what to do.
class SecurityConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// What the link layer needs. Plaintext when `own` is empty.
struct LinkSecurity {
  std::optional<KeyPair> own;  // this process's key pair (CURVE)
  AllowList allowed;           // the clients its CURVE server sockets accept
  bool curve() const { return own.has_value(); }
  static LinkSecurity Insecure() { return {}; }
};

// One worker as a main robot names it: "tcp://robot2:5600@robot2.pub" (secure) or
// "tcp://robot2:5600" (--insecure only).
struct WorkerAddress {
  std::string endpoint;
  std::optional<PublicKey> key;  // the worker's public key: the only server the link talks to
  std::string key_name;          // its file's stem, for the logs
};

// The worker's settings as given.
struct WorkerSecuritySettings {
  std::string secret_key;  // --secret-key FILE ("" when not given)
  std::string allow_keys;  // --allow-keys DIR
  bool insecure = false;   // --insecure
};

// Reads the key files. Throws SecurityConfigError for missing or contradictory settings and
// KeyError (naming file and line) for a bad key file.
LinkSecurity WorkerLinkSecurity(const WorkerSecuritySettings& settings);

// The main robot's settings as given.
struct MainSecuritySettings {
  std::string secret_key;            // --secret-key FILE / ROS parameter secret_key
  bool insecure = false;             // --insecure / ROS parameter insecure
  std::vector<std::string> workers;  // --workers items, ENDPOINT[@FILE]
  int spawn_workers = 0;             // --spawn-workers K
};

// A main robot's links: its own security (the allow-list holds the workers' keys: they connect to
// its Stateful PUB and PULL) and each named worker with its key.
struct MainLinks {
  LinkSecurity security;
  std::vector<WorkerAddress> workers;
  // With --spawn-workers and no --secret-key, `security.own` is a throwaway pair made here.
};

MainLinks MainLinkSecurity(const MainSecuritySettings& settings);

// Splits "ENDPOINT@FILE" at its last '@' (ZeroMQ endpoints hold none); "" FILE when there is none.
std::pair<std::string, std::string> SplitWorkerItem(std::string_view item);

// Throwaway keys for workers this process spawns (--spawn-workers): a private directory (mode
// 0700) holding worker-K.key files and allow/main.pub with the main robot's public key. Each
// worker reads its files when it starts; the directory is removed by Remove() or the destructor.
class ThrowawayKeys {
 public:
  ThrowawayKeys(const KeyPair& main, int workers);
  ~ThrowawayKeys();
  ThrowawayKeys(const ThrowawayKeys&) = delete;
  ThrowawayKeys& operator=(const ThrowawayKeys&) = delete;

  // Arguments for worker k: --secret-key DIR/worker-k.key --allow-keys DIR/allow
  std::vector<std::string> WorkerArguments(int k) const;
  const KeyPair& worker_key(int k) const { return workers_.at(static_cast<std::size_t>(k)); }
  const std::filesystem::path& directory() const { return directory_; }
  void Remove();

 private:
  std::filesystem::path directory_;
  std::vector<KeyPair> workers_;
};

// The line a process logs at start with --insecure.
std::string InsecureWarning(std::string_view role);

}  // namespace dgmap::security
