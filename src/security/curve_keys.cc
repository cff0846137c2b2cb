#include "security/curve_keys.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <map>
#include <optional>

#include <zmq.h>

namespace dgmap::security {
namespace {

constexpr std::string_view kZ85Alphabet =
    "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#";
constexpr std::string_view kPublicField = "public-key";
constexpr std::string_view kSecretField = "secret-key";
constexpr std::size_t kMaxKeyFileBytes = 4096;  // a key file is ~200 bytes

std::string Errno(int error) { return std::strerror(error); }

// Checks that `z85` is 40 Z85 characters that decode to 32 bytes; throws naming `where`.
void CheckZ85Key(std::string_view z85, std::string_view where) {
  if (z85.size() != kZ85KeyLength) {
    throw KeyError(std::string(where) + ": not a Z85 key: expected " +
                   std::to_string(kZ85KeyLength) + " characters, found " +
                   std::to_string(z85.size()));
  }
  const auto bad = std::find_if(z85.begin(), z85.end(), [](char c) {
    return kZ85Alphabet.find(c) == std::string_view::npos;
  });
  if (bad != z85.end()) {
    throw KeyError(std::string(where) + ": not a Z85 key: character " +
                   std::to_string(bad - z85.begin() + 1) + " is not in the Z85 alphabet");
  }
  std::array<std::uint8_t, 32> raw{};
  const std::string text(z85);
  if (zmq_z85_decode(raw.data(), text.c_str()) == nullptr) {
    throw KeyError(std::string(where) + ": not a Z85 key (it does not decode)");
  }
}

// The fields of a key file: name → (value, line).
struct KeyFields {
  std::map<std::string, std::pair<std::string, std::size_t>, std::less<>> values;
};

std::string_view Trim(std::string_view text) {
  const std::size_t begin = text.find_first_not_of(" \t\r");
  if (begin == std::string_view::npos) return {};
  const std::size_t end = text.find_last_not_of(" \t\r");
  return text.substr(begin, end - begin + 1);
}

KeyFields ParseKeyFile(const std::string& path, std::string_view text) {
  KeyFields fields;
  std::size_t line_number = 0;
  std::size_t start = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = Trim(text.substr(start, end - start));
    start = end + 1;
    ++line_number;
    if (line.empty() || line.front() == '#') continue;
    const std::string where = path + ":" + std::to_string(line_number);
    const std::size_t equals = line.find('=');
    if (equals == std::string_view::npos) {
      throw KeyError(where + ": expected 'public-key = \"...\"' or 'secret-key = \"...\"'");
    }
    const std::string_view name = Trim(line.substr(0, equals));
    std::string_view value = Trim(line.substr(equals + 1));
    if (name != kPublicField && name != kSecretField) {
      throw KeyError(where + ": unknown field '" + std::string(name.substr(0, 40)) +
                     "' (a key file has public-key and secret-key lines)");
    }
    if (value.size() >= 2 && value.front() == '"' && value.back() == '"') {
      value = value.substr(1, value.size() - 2);
    }
    if (fields.values.contains(name)) throw KeyError(where + ": " + std::string(name) + " twice");
    CheckZ85Key(value, where + ": " + std::string(name));
    fields.values.emplace(std::string(name), std::make_pair(std::string(value), line_number));
  }
  return fields;
}

// Reads a whole small file through an open descriptor.
std::string ReadSmallFile(int fd, const std::string& path) {
  std::string text;
  std::array<char, 1024> buffer{};
  while (true) {
    const ssize_t count = read(fd, buffer.data(), buffer.size());
    if (count < 0) {
      if (errno == EINTR) continue;
      throw KeyError(path + ": cannot read: " + Errno(errno));
    }
    if (count == 0) break;
    text.append(buffer.data(), static_cast<std::size_t>(count));
    if (text.size() > kMaxKeyFileBytes) {
      throw KeyError(path + ": too large for a key file (more than " +
                     std::to_string(kMaxKeyFileBytes) + " bytes)");
    }
  }
  return text;
}

class FileDescriptor {
 public:
  explicit FileDescriptor(int fd) : fd_(fd) {}
  ~FileDescriptor() {
    if (fd_ >= 0) close(fd_);
  }
  FileDescriptor(const FileDescriptor&) = delete;
  FileDescriptor& operator=(const FileDescriptor&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

// Opens a key file for reading; `secret` also refuses a file its group or others may access.
std::string ReadKeyFileText(const std::filesystem::path& path, bool secret) {
  const std::string name = path.string();
  const FileDescriptor fd(open(name.c_str(), O_RDONLY | O_CLOEXEC));
  if (fd.get() < 0) throw KeyError(name + ": cannot open: " + Errno(errno));
  struct stat status {};
  if (fstat(fd.get(), &status) != 0) throw KeyError(name + ": cannot stat: " + Errno(errno));
  if (!S_ISREG(status.st_mode)) throw KeyError(name + ": not a regular file");
  if (secret && (status.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(status.st_mode & 07777));
    throw KeyError(name + ": secret key file is accessible by others (mode " + mode +
                   "); make it private with: chmod 600 " + name);
  }
  return ReadSmallFile(fd.get(), name);
}

const std::pair<std::string, std::size_t>& Required(const KeyFields& fields,
                                                     std::string_view field,
                                                     const std::string& path) {
  const auto it = fields.values.find(field);
  if (it == fields.values.end()) {
    throw KeyError(path + ": no " + std::string(field) + " line (not a dgmap key file?)");
  }
  return it->second;
}

// Writes `text` to a new file (O_EXCL) with `mode`; throws naming the file.
void WriteNewFile(const std::filesystem::path& path, std::string_view text, mode_t mode) {
  const std::string name = path.string();
  const FileDescriptor fd(open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode));
  if (fd.get() < 0) {
    if (errno == EEXIST) {
      throw KeyError(name + ": already exists; not overwriting it (remove it first, or pick "
                            "another name)");
    }
    throw KeyError(name + ": cannot create: " + Errno(errno));
  }
  // The umask may have removed bits from `mode`; a secret file must not have gained any.
  if (fchmod(fd.get(), mode) != 0) throw KeyError(name + ": cannot chmod: " + Errno(errno));
  std::size_t written = 0;
  while (written < text.size()) {
    const ssize_t count = write(fd.get(), text.data() + written, text.size() - written);
    if (count < 0) {
      if (errno == EINTR) continue;
      throw KeyError(name + ": cannot write: " + Errno(errno));
    }
    written += static_cast<std::size_t>(count);
  }
  if (fsync(fd.get()) != 0) throw KeyError(name + ": cannot write: " + Errno(errno));
}

std::filesystem::path WithSuffix(const std::filesystem::path& base, std::string_view suffix) {
  std::filesystem::path path = base;
  path += suffix;
  return path;
}

}  // namespace

PublicKey PublicKey::FromZ85(std::string_view z85, std::string_view where) {
  CheckZ85Key(z85, where);
  PublicKey key;
  key.z85_ = std::string(z85);
  return key;
}

KeyPair KeyPair::Generate() {
  std::array<char, kZ85KeyLength + 1> public_text{};
  std::array<char, kZ85KeyLength + 1> secret_text{};
  if (zmq_curve_keypair(public_text.data(), secret_text.data()) != 0) {
    throw KeyError(std::string("cannot make a CURVE key pair: ") + zmq_strerror(zmq_errno()) +
                   " (is libzmq built with CURVE?)");
  }
  KeyPair pair = FromZ85(public_text.data(), secret_text.data(), "generated key pair");
  explicit_bzero(secret_text.data(), secret_text.size());
  return pair;
}

KeyPair KeyPair::FromZ85(std::string_view public_z85, std::string_view secret_z85,
                         std::string_view where) {
  CheckZ85Key(secret_z85, std::string(where) + ": secret-key");
  KeyPair pair;
  pair.public_key_ = PublicKey::FromZ85(public_z85, std::string(where) + ": public-key");
  pair.secret_z85_ = std::string(secret_z85);
  std::array<char, kZ85KeyLength + 1> derived{};
  if (zmq_curve_public(derived.data(), pair.secret_z85_.c_str()) != 0 ||
      std::string_view(derived.data()) != public_z85) {
    throw KeyError(std::string(where) +
                   ": the public-key is not the public key of the secret-key (the lines come "
                   "from different key pairs)");
  }
  return pair;
}

KeyPair::~KeyPair() { explicit_bzero(secret_z85_.data(), secret_z85_.size()); }

AllowList::AllowList(std::vector<AllowedKey> keys) : keys_(std::move(keys)) {}

const AllowedKey* AllowList::Find(const PublicKey& key) const {
  const auto it = std::find_if(keys_.begin(), keys_.end(),
                               [&](const AllowedKey& allowed) { return allowed.key == key; });
  return it == keys_.end() ? nullptr : &*it;
}

const AllowedKey* AllowList::FindRaw(std::string_view raw_32_bytes) const {
  if (raw_32_bytes.size() != 32) return nullptr;
  return Find(PublicKey::FromZ85(Z85Encode32(raw_32_bytes)));
}

std::pair<std::filesystem::path, std::filesystem::path> WriteKeyPair(
    const std::filesystem::path& base, const KeyPair& pair) {
  const std::filesystem::path public_path = WithSuffix(base, ".pub");
  const std::filesystem::path secret_path = WithSuffix(base, ".key");
  for (const auto& path : {public_path, secret_path}) {
    if (std::filesystem::exists(std::filesystem::symlink_status(path))) {
      throw KeyError(path.string() +
                     ": already exists; not overwriting it (remove it first, or pick another "
                     "name)");
    }
  }
  const std::string name = base.filename().string();
  const std::string public_line = "public-key = \"" + pair.public_key().z85() + "\"\n";
  WriteNewFile(secret_path,
               "# dgmap CURVE secret key of " + name +
                   ". Keep it on this machine only, readable by its owner only.\n" +
                   public_line + "secret-key = \"" + pair.secret_z85() + "\"\n",
               0600);
  try {
    WriteNewFile(public_path,
                 "# dgmap CURVE public key of " + name +
                     ". Copy it to the peers that must accept " + name + ".\n" + public_line,
                 0644);
  } catch (...) {
    std::error_code ignored;
    std::filesystem::remove(secret_path, ignored);
    throw;
  }
  return {public_path, secret_path};
}

PublicKey ReadPublicKeyFile(const std::filesystem::path& path) {
  const std::string name = path.string();
  const KeyFields fields = ParseKeyFile(name, ReadKeyFileText(path, false));
  const auto& [value, line] = Required(fields, kPublicField, name);
  return PublicKey::FromZ85(value, name + ":" + std::to_string(line));
}

KeyPair ReadSecretKeyFile(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::string text = ReadKeyFileText(path, true);
  const KeyFields fields = ParseKeyFile(name, text);
  explicit_bzero(text.data(), text.size());
  const auto& secret = Required(fields, kSecretField, name);
  const auto& public_key = Required(fields, kPublicField, name);
  return KeyPair::FromZ85(public_key.first, secret.first, name);
}

AllowList ReadAllowedKeys(const std::filesystem::path& directory) {
  const std::string name = directory.string();
  std::error_code error;
  if (!std::filesystem::is_directory(directory, error)) {
    throw KeyError(name + ": not a directory of public keys (*.pub)" +
                   (error ? ": " + error.message() : std::string()));
  }
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(directory, error)) {
    if (entry.path().extension() == ".pub") files.push_back(entry.path());
  }
  if (error) throw KeyError(name + ": cannot list: " + error.message());
  if (files.empty()) {
    throw KeyError(name + ": no public key files (*.pub); copy the .pub files of the peers to "
                          "accept there (make them with: dgmap keygen NAME)");
  }
  std::sort(files.begin(), files.end());
  return ReadAllowedKeyFiles(files);
}

AllowList ReadAllowedKeyFiles(const std::vector<std::filesystem::path>& files) {
  std::vector<AllowedKey> keys;
  for (const std::filesystem::path& file : files) {
    keys.push_back({ReadPublicKeyFile(file), file.stem().string(), file});
  }
  return AllowList(std::move(keys));
}

std::string Z85Encode32(std::string_view raw_32_bytes) {
  if (raw_32_bytes.size() != 32) throw KeyError("a CURVE key has 32 bytes");
  std::array<char, kZ85KeyLength + 1> text{};
  zmq_z85_encode(text.data(), reinterpret_cast<const std::uint8_t*>(raw_32_bytes.data()), 32);
  return text.data();
}

}  // namespace dgmap::security
