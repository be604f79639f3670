// The server's sessions by id, with their owners. Every lookup names the calling identity:
// another identity's session is PERMISSION_DENIED, never returned.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/session.h"

namespace haustra::server {

// Metadata key that names the session on every call.
inline constexpr char kSessionIdMetadataKey[] = "haustra-session-id";

// 1 to 128 characters from [A-Za-z0-9._-]; INVALID_ARGUMENT saying so otherwise.
absl::Status ValidateSessionId(const std::string& id);

// 128 random bits from the operating system's CSPRNG (std::random_device, i.e. getrandom /
// /dev/urandom on Linux) as 32 lower-case hex characters.
std::string RandomSessionId();

class SessionRegistry {
 public:
  explicit SessionRegistry(int max_sessions) : max_sessions_(max_sessions) {}

  // RESOURCE_EXHAUSTED when max_sessions are held.
  absl::Status CheckCapacity() const;
  // Adds a session: RESOURCE_EXHAUSTED when full, ALREADY_EXISTS when its owner already has
  // that id, PERMISSION_DENIED when another identity has it.
  absl::Status Add(std::shared_ptr<Session> session);
  // NOT_FOUND or PERMISSION_DENIED.
  absl::StatusOr<std::shared_ptr<Session>> Find(const std::string& id,
                                                const std::string& identity) const;
  // Find and remove.
  absl::StatusOr<std::shared_ptr<Session>> Remove(const std::string& id,
                                                  const std::string& identity);
  // The identity's sessions, by id.
  std::vector<std::shared_ptr<Session>> OwnedBy(const std::string& identity) const;
  // Removes and returns the sessions without a stream for longer than idle.
  std::vector<std::shared_ptr<Session>> RemoveIdle(absl::Time now, absl::Duration idle);
  std::vector<std::shared_ptr<Session>> RemoveAll();
  int size() const;

 private:
  const int max_sessions_;
  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<Session>> sessions_ ABSL_GUARDED_BY(mu_);
};

}  // namespace haustra::server
