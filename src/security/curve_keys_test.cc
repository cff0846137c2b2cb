// Key files: a written pair reads back, the secret file is private, nothing is overwritten, and
// each kind of malformed file or directory is an error naming the file (and line).

#include "security/curve_keys.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include <zmq.h>

#include "testing/temporary_directory.h"

namespace dgmap::security {
namespace {

class ScratchDirectory : public ::dgmap::testing::TemporaryDirectory {
 public:
  ScratchDirectory() : TemporaryDirectory("dgmap_keys_test") {}
};

void WriteText(const std::filesystem::path& path, const std::string& text, mode_t mode = 0644) {
  std::ofstream(path) << text;
  chmod(path.c_str(), mode);
}

mode_t Mode(const std::filesystem::path& path) {
  struct stat status {};
  EXPECT_EQ(stat(path.c_str(), &status), 0);
  return status.st_mode & 07777;
}

// The message of the KeyError `read` throws ("" when it throws none).
template <typename Read>
std::string ErrorOf(Read read) {
  try {
    read();
  } catch (const KeyError& error) {
    return error.what();
  }
  return "";
}

TEST(CurveKeys, WrittenPairReadsBackWithPrivateSecretFile) {
  ScratchDirectory directory;
  const KeyPair pair = KeyPair::Generate();
  const auto [public_path, secret_path] = WriteKeyPair(directory / "robot2", pair);
  EXPECT_EQ(public_path, directory / "robot2.pub");
  EXPECT_EQ(secret_path, directory / "robot2.key");
  EXPECT_EQ(Mode(secret_path), 0600u);
  EXPECT_EQ(Mode(public_path) & 0600u, 0600u);

  const KeyPair read = ReadSecretKeyFile(secret_path);
  EXPECT_EQ(read.public_key(), pair.public_key());
  EXPECT_EQ(read.secret_z85(), pair.secret_z85());
  EXPECT_EQ(ReadPublicKeyFile(public_path), pair.public_key());
  // The public file holds no secret.
  std::ifstream in(public_path);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.find(pair.secret_z85()), std::string::npos);
  EXPECT_EQ(text.find("secret-key"), std::string::npos);
}

TEST(CurveKeys, TwoGeneratedPairsDiffer) {
  EXPECT_NE(KeyPair::Generate().public_key(), KeyPair::Generate().public_key());
}

TEST(CurveKeys, RefusesToOverwriteAndLeavesNothingHalfWritten) {
  ScratchDirectory directory;
  WriteKeyPair(directory / "a", KeyPair::Generate());
  const std::string first = ReadPublicKeyFile(directory / "a.pub").z85();
  EXPECT_NE(ErrorOf([&] { WriteKeyPair(directory / "a", KeyPair::Generate()); })
                .find("a.pub: already exists; not overwriting it"),
            std::string::npos);
  EXPECT_EQ(ReadPublicKeyFile(directory / "a.pub").z85(), first);
  // Only the .pub exists: the .key is not written either.
  WriteText(directory / "b.pub", "x");
  EXPECT_NE(ErrorOf([&] { WriteKeyPair(directory / "b", KeyPair::Generate()); })
                .find("b.pub: already exists"),
            std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(directory / "b.key"));
  // A directory that does not exist.
  EXPECT_NE(ErrorOf([&] { WriteKeyPair(directory / "none" / "c", KeyPair::Generate()); })
                .find("none/c.key: cannot create: No such file or directory"),
            std::string::npos);
}

TEST(CurveKeys, RefusesASecretFileOthersCanRead) {
  ScratchDirectory directory;
  const auto [public_path, secret_path] = WriteKeyPair(directory / "k", KeyPair::Generate());
  chmod(secret_path.c_str(), 0644);
  EXPECT_EQ(ErrorOf([&] { ReadSecretKeyFile(secret_path); }),
            secret_path.string() +
                ": secret key file is accessible by others (mode 0644); make it private with: "
                "chmod 600 " +
                secret_path.string());
  chmod(secret_path.c_str(), 0640);
  EXPECT_NE(ErrorOf([&] { ReadSecretKeyFile(secret_path); }).find("(mode 0640)"),
            std::string::npos);
  chmod(secret_path.c_str(), 0400);
  EXPECT_EQ(ErrorOf([&] { ReadSecretKeyFile(secret_path); }), "");
}

TEST(CurveKeys, MalformedFilesNameFileAndLine) {
  ScratchDirectory directory;
  const KeyPair pair = KeyPair::Generate();
  const KeyPair other = KeyPair::Generate();
  const std::string key = pair.public_key().z85();
  const auto pub = directory / "bad.pub";
  const auto error_of_public = [&](const std::string& text) {
    WriteText(pub, text);
    return ErrorOf([&] { ReadPublicKeyFile(pub); });
  };
  const std::string where = pub.string() + ":";
  EXPECT_EQ(error_of_public("# c\n\npublic-key = \"" + key.substr(0, 39) + "\"\n"),
            where + "3: public-key: not a Z85 key: expected 40 characters, found 39");
  EXPECT_EQ(error_of_public("public-key = \"" + key.substr(0, 39) + "~\"\n"),
            where + "1: public-key: not a Z85 key: character 40 is not in the Z85 alphabet");
  EXPECT_EQ(error_of_public("public_key = \"" + key + "\"\n"),
            where +
                "1: unknown field 'public_key' (a key file has public-key and secret-key lines)");
  EXPECT_EQ(error_of_public("just the key, no field name\n"),
            where + "1: expected 'public-key = \"...\"' or 'secret-key = \"...\"'");
  EXPECT_EQ(error_of_public("public-key = " + key + "\npublic-key = " + key + "\n"),
            where + "2: public-key twice");
  EXPECT_EQ(error_of_public("# only a comment\n"),
            pub.string() + ": no public-key line (not a dgmap key file?)");
  EXPECT_EQ(error_of_public(std::string(5000, '#')),
            pub.string() + ": too large for a key file (more than 4096 bytes)");
  EXPECT_NE(ErrorOf([&] { ReadPublicKeyFile(directory / "missing.pub"); })
                .find("missing.pub: cannot open: No such file or directory"),
            std::string::npos);

  // A secret file whose two lines come from different pairs, or that lacks its secret.
  const auto secret = directory / "bad.key";
  WriteText(secret,
            "public-key = \"" + other.public_key().z85() + "\"\nsecret-key = \"" +
                pair.secret_z85() + "\"\n",
            0600);
  EXPECT_EQ(ErrorOf([&] { ReadSecretKeyFile(secret); }),
            secret.string() +
                ": the public-key is not the public key of the secret-key (the lines come from "
                "different key pairs)");
  WriteText(secret, "public-key = \"" + key + "\"\n", 0600);
  EXPECT_EQ(ErrorOf([&] { ReadSecretKeyFile(secret); }),
            secret.string() + ": no secret-key line (not a dgmap key file?)");
}

TEST(CurveKeys, AllowedKeysDirectory) {
  ScratchDirectory directory;
  const KeyPair a = KeyPair::Generate();
  const KeyPair b = KeyPair::Generate();
  WriteKeyPair(directory / "robot_b", b);
  WriteKeyPair(directory / "robot_a", a);
  WriteText(directory / "README", "not a key");
  const AllowList list = ReadAllowedKeys(directory.path());
  ASSERT_EQ(list.keys().size(), 2u);
  EXPECT_EQ(list.keys()[0].name, "robot_a");  // name order
  EXPECT_EQ(list.keys()[1].name, "robot_b");
  ASSERT_NE(list.Find(b.public_key()), nullptr);
  EXPECT_EQ(list.Find(b.public_key())->name, "robot_b");
  EXPECT_EQ(list.Find(KeyPair::Generate().public_key()), nullptr);
  EXPECT_EQ(list.FindRaw("short"), nullptr);

  ScratchDirectory empty;
  WriteText(empty / "robot.key", "secret in the wrong place", 0600);
  EXPECT_EQ(ErrorOf([&] { ReadAllowedKeys(empty.path()); }),
            empty.path().string() +
                ": no public key files (*.pub); copy the .pub files of the peers to accept "
                "there (make them with: dgmap keygen NAME)");
  EXPECT_NE(ErrorOf([&] { ReadAllowedKeys(empty / "nowhere"); })
                .find("nowhere: not a directory of public keys (*.pub)"),
            std::string::npos);
  // One malformed file fails the whole directory, naming it.
  WriteText(directory / "robot_c.pub", "public-key = \"abc\"\n");
  EXPECT_EQ(ErrorOf([&] { ReadAllowedKeys(directory.path()); }),
            (directory / "robot_c.pub").string() +
                ":1: public-key: not a Z85 key: expected 40 characters, found 3");
}

TEST(CurveKeys, Z85OfRawBytesMatchesTheKeyText) {
  const KeyPair pair = KeyPair::Generate();
  std::string raw(32, '\0');
  ASSERT_NE(zmq_z85_decode(reinterpret_cast<std::uint8_t*>(raw.data()),
                           pair.public_key().z85().c_str()),
            nullptr);
  EXPECT_EQ(Z85Encode32(raw), pair.public_key().z85());
  EXPECT_THROW(Z85Encode32("abc"), KeyError);
}

}  // namespace
}  // namespace dgmap::security
