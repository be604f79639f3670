#include "server/session_registry.h"

#include <cstdint>
#include <random>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace haustra::server {
namespace {

absl::Status NotFound(const std::string& id) {
  return absl::NotFoundError(absl::StrCat(
      "no session \"", id, "\" on this server (never opened, closed, or expired after the idle "
      "timeout): open a new one"));
}

absl::Status NotYours(const std::string& id) {
  return absl::PermissionDeniedError(
      absl::StrCat("session \"", id, "\" belongs to another client identity"));
}

}  // namespace

absl::Status ValidateSessionId(const std::string& id) {
  if (id.empty() || id.size() > 128) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session id (metadata \"haustra-session-id\") must have 1 to 128 characters, got ",
        id.size()));
  }
  for (char c : id) {
    if (!absl::ascii_isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return absl::InvalidArgumentError(
          "session id (metadata \"haustra-session-id\") may only contain A-Z a-z 0-9 . _ -");
    }
  }
  return absl::OkStatus();
}

std::string RandomSessionId() {
  std::random_device device;  // getrandom(2) / /dev/urandom with libstdc++ on Linux
  static constexpr char kHex[] = "0123456789abcdef";
  std::string id;
  id.reserve(32);
  for (int word = 0; word < 4; ++word) {
    uint32_t bits = device();
    for (int nibble = 0; nibble < 8; ++nibble) {
      id.push_back(kHex[bits & 0xF]);
      bits >>= 4;
    }
  }
  return id;
}

absl::Status SessionRegistry::CheckCapacity() const {
  std::lock_guard<std::mutex> lock(mu_);
  if (static_cast<int>(sessions_.size()) >= max_sessions_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server holds its maximum of ", max_sessions_,
        " sessions: close finished sessions (CloseSession) or try another replica"));
  }
  return absl::OkStatus();
}

absl::Status SessionRegistry::Add(std::shared_ptr<Session> session) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(session->id());
  if (it != sessions_.end()) {
    if (it->second->owner() != session->owner()) return NotYours(session->id());
    return absl::AlreadyExistsError(absl::StrCat(
        "session \"", session->id(), "\" already exists: resume it, or choose another id"));
  }
  if (static_cast<int>(sessions_.size()) >= max_sessions_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server holds its maximum of ", max_sessions_,
        " sessions: close finished sessions (CloseSession) or try another replica"));
  }
  const std::string id = session->id();
  sessions_.emplace(id, std::move(session));
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Find(const std::string& id,
                                                               const std::string& identity) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return NotFound(id);
  if (it->second->owner() != identity) return NotYours(id);
  return it->second;
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Remove(const std::string& id,
                                                                 const std::string& identity) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(id);
  if (it == sessions_.end()) return NotFound(id);
  if (it->second->owner() != identity) return NotYours(id);
  std::shared_ptr<Session> session = std::move(it->second);
  sessions_.erase(it);
  return session;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::OwnedBy(const std::string& identity) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::shared_ptr<Session>> out;
  for (const auto& [id, session] : sessions_) {
    if (session->owner() == identity) out.push_back(session);
  }
  return out;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::RemoveIdle(absl::Time now,
                                                                  absl::Duration idle) {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::shared_ptr<Session>> out;
  for (auto it = sessions_.begin(); it != sessions_.end();) {
    if (it->second->IdleLongerThan(now, idle)) {
      out.push_back(std::move(it->second));
      it = sessions_.erase(it);
    } else {
      ++it;
    }
  }
  return out;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::RemoveAll() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::shared_ptr<Session>> out;
  for (auto& [id, session] : sessions_) out.push_back(std::move(session));
  sessions_.clear();
  return out;
}

int SessionRegistry::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(sessions_.size());
}

}  // namespace haustra::server
