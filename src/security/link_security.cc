#include "security/link_security.h"

#include <stdlib.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <system_error>

namespace dgmap::security {
namespace {

constexpr std::string_view kHowToMakeKeys =
    "make a key pair on each robot with `dgmap keygen NAME` (writes NAME.pub and NAME.key, see "
    "docs/SECURITY.md)";

std::string NoKeysMessage(std::string_view role, std::string_view what_to_pass) {
  return std::string(role) + ": no keys and no --insecure, so it will not start (fail closed): " +
         std::string(kHowToMakeKeys) + ", then " + std::string(what_to_pass) +
         "; or pass --insecure for plaintext without authentication on a trusted network";
}

}  // namespace

LinkSecurity WorkerLinkSecurity(const WorkerSecuritySettings& settings) {
  const bool keys = !settings.secret_key.empty() || !settings.allow_keys.empty();
  if (settings.insecure && keys)
    throw SecurityConfigError(
        "worker: --insecure contradicts --secret-key/--allow-keys: give the keys or --insecure");
  if (settings.insecure) return LinkSecurity::Insecure();
  if (!keys)
    throw SecurityConfigError(
        NoKeysMessage("worker",
                      "start the worker with --secret-key NAME.key --allow-keys DIR (DIR: the .pub "
                      "files of the main robots it may serve)"));
  if (settings.secret_key.empty())
    throw SecurityConfigError("worker: --allow-keys needs --secret-key FILE (this worker's .key)");
  if (settings.allow_keys.empty())
    throw SecurityConfigError(
        "worker: --secret-key needs --allow-keys DIR (the .pub files of the main robots it may "
        "serve)");
  LinkSecurity security;
  security.own = ReadSecretKeyFile(settings.secret_key);
  security.allowed = ReadAllowedKeys(settings.allow_keys);
  return security;
}

std::pair<std::string, std::string> SplitWorkerItem(std::string_view item) {
  const std::size_t at = item.rfind('@');
  if (at == std::string_view::npos) return {std::string(item), ""};
  return {std::string(item.substr(0, at)), std::string(item.substr(at + 1))};
}

MainLinks MainLinkSecurity(const MainSecuritySettings& settings) {
  if (settings.insecure && !settings.secret_key.empty())
    throw SecurityConfigError(
        "main robot: --insecure contradicts --secret-key: give the key or --insecure");
  if (settings.spawn_workers < 0)
    throw SecurityConfigError("main robot: --spawn-workers must not be negative");
  MainLinks links;
  std::vector<std::filesystem::path> key_files;
  for (const std::string& item : settings.workers) {
    auto [endpoint, file] = SplitWorkerItem(item);
    if (endpoint.empty())
      throw SecurityConfigError("--workers: '" + item + "' has no endpoint (tcp://HOST:PORT)");
    if (item.find('@') != std::string::npos && file.empty())
      throw SecurityConfigError("--workers: '" + item + "' has an '@' but no key file after it");
    WorkerAddress worker{endpoint, std::nullopt, ""};
    if (!file.empty()) {
      if (settings.insecure)
        throw SecurityConfigError("--workers: '" + item +
                                  "' names a worker key, but --insecure makes every link "
                                  "plaintext: drop --insecure or the @" +
                                  file);
      worker.key = ReadPublicKeyFile(file);
      worker.key_name = std::filesystem::path(file).stem().string();
      key_files.emplace_back(file);
    } else if (!settings.insecure) {
      if (settings.secret_key.empty()) {
        throw SecurityConfigError(
            NoKeysMessage("main robot",
                          "start it with --secret-key NAME.key and name each worker with its "
                          "public key, --workers tcp://robot2:5600@robot2.pub"));
      }
      throw SecurityConfigError("--workers: '" + item +
                                "' has no public key: name it as ENDPOINT@FILE.pub (the "
                                "worker's NAME.pub from `dgmap keygen NAME`), or use --insecure");
    }
    links.workers.push_back(std::move(worker));
  }
  if (settings.insecure) return links;
  if (!settings.secret_key.empty()) {
    links.security.own = ReadSecretKeyFile(settings.secret_key);
  } else if (!key_files.empty()) {
    throw SecurityConfigError(
        "main robot: --workers names worker keys, but --secret-key FILE (this robot's .key from "
        "`dgmap keygen NAME`) is missing");
  } else if (!settings.workers.empty()) {
    throw SecurityConfigError(
        NoKeysMessage("main robot",
                      "start it with --secret-key NAME.key and name each worker with its public "
                      "key, --workers tcp://robot2:5600@robot2.pub"));
  } else if (settings.spawn_workers > 0) {
    links.security.own = KeyPair::Generate();  // throwaway: only its own spawned workers know it
  }
  if (!key_files.empty()) links.security.allowed = ReadAllowedKeyFiles(key_files);
  return links;
}

ThrowawayKeys::ThrowawayKeys(const KeyPair& main, int workers) {
  std::string pattern = (std::filesystem::temp_directory_path() / "dgmap-keys-XXXXXX").string();
  if (mkdtemp(pattern.data()) == nullptr)
    throw KeyError(pattern +
                   ": cannot make a directory for throwaway keys: " + std::strerror(errno));
  directory_ = pattern;  // mkdtemp makes it 0700
  try {
    for (int k = 0; k < workers; ++k) {
      workers_.push_back(KeyPair::Generate());
      WriteKeyPair(directory_ / ("worker-" + std::to_string(k)), workers_.back());
    }
    std::filesystem::create_directory(directory_ / "allow");
    std::ofstream pub(directory_ / "allow" / "main.pub");
    pub << "# dgmap CURVE public key of the main robot that spawned these workers\n"
        << "public-key = \"" << main.public_key().z85() << "\"\n";
    if (!pub.flush())
      throw KeyError((directory_ / "allow" / "main.pub").string() + ": cannot write");
  } catch (...) {
    Remove();
    throw;
  }
}

ThrowawayKeys::~ThrowawayKeys() { Remove(); }

void ThrowawayKeys::Remove() {
  if (directory_.empty()) return;
  std::error_code ignored;
  std::filesystem::remove_all(directory_, ignored);
  directory_.clear();
}

std::vector<std::string> ThrowawayKeys::WorkerArguments(int k) const {
  if (directory_.empty()) throw std::logic_error("ThrowawayKeys: the keys were removed already");
  return {"--secret-key", (directory_ / ("worker-" + std::to_string(k) + ".key")).string(),
          "--allow-keys", (directory_ / "allow").string()};
}

std::string InsecureWarning(std::string_view role) {
  return std::string(role) +
         ": --insecure: links are plaintext and unauthenticated; anyone who reaches them can read "
         "the scans and maps and send work (use keys on a network others can reach: "
         "docs/SECURITY.md)";
}

}  // namespace dgmap::security
