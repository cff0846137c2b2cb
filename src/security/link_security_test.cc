// The security settings of a worker and a main robot: keys or --insecure, never neither (fail
// closed, with a message saying how to make keys); contradictions refused; --workers items with
// their key files; the throwaway keys of --spawn-workers.

#include "security/link_security.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

namespace dgmap::security {
namespace {

// Settings with every field named (designated initializers that leave fields out are warned of).
WorkerSecuritySettings Worker(std::string secret_key, std::string allow_keys,
                              bool insecure = false) {
  return {std::move(secret_key), std::move(allow_keys), insecure};
}
MainSecuritySettings Main(std::string secret_key, bool insecure, std::vector<std::string> workers,
                          int spawn_workers = 0) {
  return {std::move(secret_key), insecure, std::move(workers), spawn_workers};
}

template <typename Call>
std::string ErrorOf(Call call) {
  try {
    call();
  } catch (const std::exception& error) {
    return error.what();
  }
  return "";
}

// A directory with the keys of a main robot ("main.key") and two workers (worker-K.key/.pub, the
// allow-list allow/ holding main.pub): ThrowawayKeys makes exactly that.
struct Keys {
  KeyPair main = KeyPair::Generate();
  ThrowawayKeys files{main, 2};
  Keys() { WriteKeyPair(files.directory() / "main", main); }
  std::string operator()(const std::string& name) const {
    return (files.directory() / name).string();
  }
};

TEST(WorkerLinkSecurity, NeitherKeysNorInsecureIsRefusedWithHowToMakeKeys) {
  const std::string error = ErrorOf([] { WorkerLinkSecurity(Worker("", "")); });
  EXPECT_NE(error.find("will not start"), std::string::npos) << error;
  EXPECT_NE(error.find("dgmap keygen NAME"), std::string::npos) << error;
  EXPECT_NE(error.find("--allow-keys"), std::string::npos) << error;
  EXPECT_NE(error.find("--insecure"), std::string::npos) << error;
}

TEST(WorkerLinkSecurity, KeysGiveCurveWithTheAllowList) {
  const Keys keys;
  const LinkSecurity security = WorkerLinkSecurity(Worker(keys("worker-0.key"), keys("allow")));
  ASSERT_TRUE(security.curve());
  EXPECT_EQ(security.own->public_key(), keys.files.worker_key(0).public_key());
  ASSERT_EQ(security.allowed.keys().size(), 1U);
  EXPECT_NE(security.allowed.Find(keys.main.public_key()), nullptr);
  EXPECT_EQ(security.allowed.Find(keys.files.worker_key(1).public_key()), nullptr);
}

TEST(WorkerLinkSecurity, InsecureIsPlaintextAndContradictionsAreRefused) {
  EXPECT_FALSE(WorkerLinkSecurity(Worker("", "", true)).curve());
  const Keys keys;
  EXPECT_NE(ErrorOf([&] {
              WorkerLinkSecurity(Worker(keys("worker-0.key"), "", true));
            }).find("contradicts"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              WorkerLinkSecurity(Worker(keys("worker-0.key"), ""));
            }).find("needs --allow-keys"),
            std::string::npos);
  EXPECT_NE(
      ErrorOf([&] { WorkerLinkSecurity(Worker("", keys("allow"))); }).find("needs --secret-key"),
      std::string::npos);
}

TEST(WorkerLinkSecurity, ABadKeyFileIsAnErrorNamingIt) {
  const Keys keys;
  chmod(keys("worker-0.key").c_str(), 0644);
  const std::string error =
      ErrorOf([&] { WorkerLinkSecurity(Worker(keys("worker-0.key"), keys("allow"))); });
  EXPECT_NE(error.find(keys("worker-0.key")), std::string::npos) << error;
  const std::string missing =
      ErrorOf([&] { WorkerLinkSecurity(Worker(keys("nothing.key"), keys("allow"))); });
  EXPECT_NE(missing.find("nothing.key"), std::string::npos) << missing;
}

TEST(MainLinkSecurity, WorkersWithKeysGiveCurveAndAcceptOnlyThoseWorkers) {
  const Keys keys;
  const MainLinks links = MainLinkSecurity(Main(keys("main.key"), false,
                                                {"tcp://127.0.0.1:5600@" + keys("worker-0.pub"),
                                                 "tcp://[::1]:5601@" + keys("worker-1.pub")}));
  ASSERT_TRUE(links.security.curve());
  EXPECT_EQ(links.security.own->public_key(), keys.main.public_key());
  ASSERT_EQ(links.workers.size(), 2U);
  EXPECT_EQ(links.workers[0].endpoint, "tcp://127.0.0.1:5600");
  EXPECT_EQ(links.workers[1].endpoint, "tcp://[::1]:5601");
  EXPECT_EQ(links.workers[1].key, keys.files.worker_key(1).public_key());
  EXPECT_EQ(links.workers[0].key_name, "worker-0");
  EXPECT_EQ(links.security.allowed.keys().size(), 2U);
  EXPECT_EQ(links.security.allowed.Find(keys.main.public_key()), nullptr);
}

TEST(MainLinkSecurity, NeitherKeysNorInsecureIsRefusedWithHowToMakeKeys) {
  const std::string error =
      ErrorOf([] { MainLinkSecurity(Main("", false, {"tcp://robot2:5600"})); });
  EXPECT_NE(error.find("will not start"), std::string::npos) << error;
  EXPECT_NE(error.find("dgmap keygen NAME"), std::string::npos) << error;
  EXPECT_NE(error.find("@robot2.pub"), std::string::npos) << error;
}

TEST(MainLinkSecurity, EachRefusalSaysWhatIsMissing) {
  const Keys keys;
  const std::string worker_pub = "tcp://h:1@" + keys("worker-0.pub");
  EXPECT_NE(ErrorOf([&] {
              MainLinkSecurity(Main(keys("main.key"), false, {"tcp://h:1"}));
            }).find("has no public key"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { MainLinkSecurity(Main("", false, {worker_pub})); }).find("--secret-key"),
            std::string::npos);
  EXPECT_NE(
      ErrorOf([&] { MainLinkSecurity(Main("", true, {worker_pub})); }).find("drop --insecure"),
      std::string::npos);
  EXPECT_NE(
      ErrorOf([&] { MainLinkSecurity(Main(keys("main.key"), true, {})); }).find("contradicts"),
      std::string::npos);
  EXPECT_NE(ErrorOf([&] {
              MainLinkSecurity(Main(keys("main.key"), false, {"tcp://h:1@"}));
            }).find("no key file"),
            std::string::npos);
}

TEST(MainLinkSecurity, InsecureIsPlaintextAndNoNetworkNeedsNoKeys) {
  const MainLinks insecure = MainLinkSecurity(Main("", true, {"tcp://h:1"}));
  EXPECT_FALSE(insecure.security.curve());
  ASSERT_EQ(insecure.workers.size(), 1U);
  EXPECT_FALSE(insecure.workers[0].key.has_value());
  EXPECT_FALSE(
      MainLinkSecurity(Main("", false, {})).security.curve());  // classical, threads, local workers
}

TEST(MainLinkSecurity, SpawnedWorkersWithoutKeysGetAThrowawayPair) {
  const MainLinks links = MainLinkSecurity(Main("", false, {}, 2));
  ASSERT_TRUE(links.security.curve());
  const MainLinks again = MainLinkSecurity(Main("", false, {}, 2));
  EXPECT_NE(links.security.own->public_key(), again.security.own->public_key());
}

TEST(ThrowawayKeys, WorkersReadTheirKeysAndAcceptOnlyTheMainRobotUntilRemoved) {
  const KeyPair main = KeyPair::Generate();
  ThrowawayKeys keys(main, 2);
  struct stat status {};
  ASSERT_EQ(stat(keys.directory().c_str(), &status), 0);
  EXPECT_EQ(status.st_mode & 077, 0U);
  const std::vector<std::string> arguments = keys.WorkerArguments(1);
  ASSERT_EQ(arguments.size(), 4U);
  const LinkSecurity worker = WorkerLinkSecurity(Worker(arguments[1], arguments[3]));
  EXPECT_EQ(worker.own->public_key(), keys.worker_key(1).public_key());
  EXPECT_NE(worker.allowed.Find(main.public_key()), nullptr);
  const std::filesystem::path directory = keys.directory();
  keys.Remove();
  EXPECT_FALSE(std::filesystem::exists(directory));
}

}  // namespace
}  // namespace dgmap::security
