// `dgmap keygen NAME` as a user types it: the pair it writes reads back through the key library,
// the secret file is 0600, a second run refuses to overwrite and says so.

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "security/curve_keys.h"
#include "testing/paths.h"

namespace dgmap {
namespace {

struct Result {
  int status = -1;
  std::string output;
};

Result Keygen(const std::string& name) {
  const std::string command =
      (testing::BinaryDir() / "dgmap").string() + " keygen '" + name + "' 2>&1";
  Result result;
  FILE* pipe = popen(command.c_str(), "r");
  char buffer[256];
  while (std::fgets(buffer, sizeof buffer, pipe) != nullptr) result.output += buffer;
  const int status = pclose(pipe);
  result.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

TEST(KeygenCommand, WritesAPairAndNeverOverwritesIt) {
  const std::filesystem::path directory =
      std::filesystem::temp_directory_path() / ("dgmap_keygen_test_" + std::to_string(getpid()));
  std::filesystem::remove_all(directory);
  std::filesystem::create_directories(directory);
  const std::string name = (directory / "robot2").string();

  const Result first = Keygen(name);
  ASSERT_EQ(first.status, 0) << first.output;
  const security::KeyPair pair = security::ReadSecretKeyFile(name + ".key");
  EXPECT_EQ(security::ReadPublicKeyFile(name + ".pub"), pair.public_key());
  EXPECT_NE(first.output.find(pair.public_key().z85()), std::string::npos) << first.output;
  struct stat status {};
  ASSERT_EQ(stat((name + ".key").c_str(), &status), 0);
  EXPECT_EQ(status.st_mode & 0777, 0600u);

  const Result second = Keygen(name);
  EXPECT_EQ(second.status, 1);
  EXPECT_EQ(second.output, "dgmap: error: " + name +
                               ".pub: already exists; not overwriting it (remove it first, or "
                               "pick another name)\n");
  EXPECT_EQ(security::ReadSecretKeyFile(name + ".key").secret_z85(), pair.secret_z85());
  std::filesystem::remove_all(directory);
}

}  // namespace
}  // namespace dgmap
