// `dgmap keygen NAME`: writes a CURVE key pair, NAME.pub (give it to the peers that must accept
// NAME) and NAME.key (mode 0600, stays on this machine). Refuses to overwrite either file.

#include <cstdio>
#include <memory>
#include <string>

#include "apps/command.h"
#include "security/curve_keys.h"

namespace dgmap::apps {
namespace {

void Setup(CLI::App& program) {
  auto name = std::make_shared<std::string>();
  CLI::App* keygen = program.add_subcommand(
      "keygen", "write a CURVE key pair NAME.pub and NAME.key (secret, mode 0600)");
  keygen->add_option("NAME", *name, "path and name of the pair, e.g. keys/robot2")->required();
  keygen->callback([name] {
    const security::KeyPair pair = security::KeyPair::Generate();
    const auto [public_path, secret_path] = security::WriteKeyPair(*name, pair);
    std::printf("dgmap keygen: wrote %s (public key %s) and %s (secret: keep it here)\n",
                public_path.c_str(), pair.public_key().z85().c_str(), secret_path.c_str());
  });
}

const CommandRegistration registration{"keygen", Setup};

}  // namespace
}  // namespace dgmap::apps
