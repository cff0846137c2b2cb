// `dgmap keygen NAME` as a user types it: the pair it writes reads back through the key library,
// the secret file is 0600, a second run refuses to overwrite and says so. And the fail-closed
// start of a worker and a main robot: keys or --insecure (which says so), never neither.

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "security/curve_keys.h"
#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap {
namespace {

struct Result {
  int status = -1;
  std::string output;
};

// Runs `dgmap ARGUMENTS` (shell words) with standard error joined to standard output.
Result Dgmap(const std::string& arguments) {
  const std::string command = (testing::BinaryDir() / "dgmap").string() + " " + arguments + " 2>&1";
  Result result;
  FILE* pipe = popen(command.c_str(), "r");
  char buffer[256];
  while (std::fgets(buffer, sizeof buffer, pipe) != nullptr) result.output += buffer;
  const int status = pclose(pipe);
  result.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

Result Keygen(const std::string& name) { return Dgmap("keygen '" + name + "'"); }

TEST(KeygenCommand, WritesAPairAndNeverOverwritesIt) {
  const testing::TemporaryDirectory scratch("dgmap_keygen_test");  // removed pass or fail
  const std::filesystem::path& directory = scratch.path();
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
}

// A worker that runs for half a second (then SIGTERM): what it says at start.
Result WorkerForAMoment(const std::string& arguments) {
  return Dgmap("worker --endpoint 'tcp://127.0.0.1:*' " + arguments +
               " 2>&1 & sleep 0.5; kill $!; wait");
}

TEST(SecureStart, AWorkerWithoutKeysOrInsecureRefusesAndSaysHowToMakeKeys) {
  const Result result = Dgmap("worker --endpoint 'tcp://127.0.0.1:*'");
  EXPECT_EQ(result.status, 1);
  EXPECT_NE(result.output.find("will not start"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("dgmap keygen NAME"), std::string::npos) << result.output;
  EXPECT_EQ(result.output.find("listening on"), std::string::npos) << result.output;
}

TEST(SecureStart, AMainRobotWithWorkersButNoKeysRefusesAndSaysHowToMakeKeys) {
  const testing::TemporaryDirectory scratch("dgmap_secure_start");  // removed pass or fail
  const std::filesystem::path& out = scratch.path();
  const std::string log = (testing::DatasetsDir() / "intel" / "intel.derived.clf.gz").string();
  for (const std::string mode : {"stateless", "stateful"}) {
    const Result result = Dgmap("run " + log + " --out " + out.string() + " --quiet --mode " +
                                mode + " --workers tcp://127.0.0.1:9");
    EXPECT_EQ(result.status, 1);
    EXPECT_NE(result.output.find("will not start"), std::string::npos) << result.output;
    EXPECT_NE(result.output.find("--workers tcp://robot2:5600@robot2.pub"), std::string::npos)
        << result.output;
  }
}

TEST(SecureStart, InsecureSaysSoAtStartAndKeysDoNot) {
  const Result insecure = WorkerForAMoment("--insecure --quiet");
  EXPECT_NE(insecure.output.find("listening on"), std::string::npos) << insecure.output;
  EXPECT_NE(insecure.output.find("--insecure: links are plaintext"), std::string::npos)
      << insecure.output;

  const testing::TemporaryDirectory scratch("dgmap_secure_worker");  // removed pass or fail
  const std::filesystem::path& directory = scratch.path();
  ASSERT_EQ(Keygen((directory / "worker").string()).status, 0);
  std::filesystem::create_directories(directory / "allow");
  ASSERT_EQ(Keygen((directory / "allow" / "main").string()).status, 0);
  std::filesystem::remove(directory / "allow" / "main.key");
  const Result secure = WorkerForAMoment("--secret-key " + (directory / "worker.key").string() +
                                         " --allow-keys " + (directory / "allow").string());
  EXPECT_NE(secure.output.find("listening on"), std::string::npos) << secure.output;
  EXPECT_EQ(secure.output.find("plaintext"), std::string::npos) << secure.output;

  const Result both = Dgmap("worker --endpoint 'tcp://127.0.0.1:*' --insecure --secret-key " +
                            (directory / "worker.key").string());
  EXPECT_EQ(both.status, 1);
  EXPECT_NE(both.output.find("contradicts"), std::string::npos) << both.output;
}

}  // namespace
}  // namespace dgmap
