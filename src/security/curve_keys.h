#pragma once
// CURVE key pairs on disk (`dgmap keygen NAME` writes NAME.pub and NAME.key) and the allow-list of
// the public keys a process accepts. Keys are ZeroMQ's: 32 bytes, written as 40 Z85 characters.
//
// File format (both files; '#' starts a comment line, blank lines are ignored):
//   NAME.pub   public-key = "<40 Z85 characters>"
//   NAME.key   public-key = "<40 Z85 characters>"
//              secret-key = "<40 Z85 characters>"        (mode 0600)
// A malformed file is a KeyError "FILE:LINE: what is wrong". A secret key file that its group or
// others may read or write is refused (as ssh refuses such a private key).

#include <cstddef>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace dgmap::security {

// Every problem with a key file or a key directory, with a message naming the file (and line).
class KeyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr std::size_t kZ85KeyLength = 40;

// A public key in Z85 (40 characters), checked to decode to 32 bytes.
class PublicKey {
 public:
  // Throws KeyError (with `where` as the message's prefix) unless `z85` is a Z85 key.
  static PublicKey FromZ85(std::string_view z85, std::string_view where = "public key");
  const std::string& z85() const { return z85_; }
  friend bool operator==(const PublicKey&, const PublicKey&) = default;

 private:
  std::string z85_;
};

// A secret key and its public key. The secret's characters are wiped when the object goes.
class KeyPair {
 public:
  static KeyPair Generate();  // zmq_curve_keypair
  // Checks that `public_z85` is the public key of `secret_z85` (zmq_curve_public).
  static KeyPair FromZ85(std::string_view public_z85, std::string_view secret_z85,
                         std::string_view where = "key pair");
  KeyPair(const KeyPair& other) = default;
  KeyPair& operator=(const KeyPair& other) = default;
  ~KeyPair();

  const PublicKey& public_key() const { return public_key_; }
  const std::string& secret_z85() const { return secret_z85_; }

 private:
  KeyPair() = default;
  PublicKey public_key_;
  std::string secret_z85_;
};

// One accepted peer: its key and a name for the logs (the file's stem, "robot1" for robot1.pub).
struct AllowedKey {
  PublicKey key;
  std::string name;
  std::filesystem::path file;
};

// The public keys a CURVE server accepts. Lookups by Z85 text or by the 32 raw bytes a ZAP request
// carries.
class AllowList {
 public:
  AllowList() = default;
  explicit AllowList(std::vector<AllowedKey> keys);

  // The entry for a key, or nullptr.
  const AllowedKey* Find(const PublicKey& key) const;
  const AllowedKey* FindRaw(std::string_view raw_32_bytes) const;
  const std::vector<AllowedKey>& keys() const { return keys_; }
  bool empty() const { return keys_.empty(); }

 private:
  std::vector<AllowedKey> keys_;
};

// Writes `base`.pub (mode 0644) and `base`.key (mode 0600) for `pair`. Refuses (KeyError) to
// overwrite either file; on a failure no file of the pair is left behind. Returns the two paths.
std::pair<std::filesystem::path, std::filesystem::path> WriteKeyPair(
    const std::filesystem::path& base, const KeyPair& pair);

// Reads a .pub file (or the public key line of a .key file).
PublicKey ReadPublicKeyFile(const std::filesystem::path& path);

// Reads a .key file; refuses one its group or others may access.
KeyPair ReadSecretKeyFile(const std::filesystem::path& path);

// Every *.pub file in `directory` (other files are ignored), in name order. Throws KeyError for a
// missing directory, a malformed file, or a directory without any .pub file (an empty allow-list
// would refuse everyone, which is never what was meant).
AllowList ReadAllowedKeys(const std::filesystem::path& directory);

// The named public key files (a main robot's `--workers ENDPOINT@FILE`), as one list.
AllowList ReadAllowedKeyFiles(const std::vector<std::filesystem::path>& files);

// Z85 text of 32 raw bytes (a ZAP request's CURVE credentials).
std::string Z85Encode32(std::string_view raw_32_bytes);

}  // namespace dgmap::security
