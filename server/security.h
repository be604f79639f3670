// Transport security and caller identity for the Haustra server (issue 5).
// CONTRACT shared by server/ (which calls it) and the security implementation (security.cc).
//
// Identity: with mutual TLS, the client certificate's subject; with bearer tokens, the identity
// the tokens file maps the token to; with neither configured, every caller is "anonymous".
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_context.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra::server {

struct SecurityConfig {
  std::string tls_cert_file;       // PEM server certificate chain; empty = no TLS
  std::string tls_key_file;        // PEM private key
  std::string tls_client_ca_file;  // PEM CA: when set, clients must present a certificate (mTLS)
  std::string tokens_file;         // "token identity" per line ('#' comments); empty = no tokens
  bool allow_insecure_remote = false;  // allow plain text on non-loopback addresses
  absl::Status Validate() const;       // files exist and pair up (cert with key)
};

// True for 127.0.0.0/8, ::1, localhost (with any port).
bool IsLoopbackAddress(const std::string& host_port);

// Credentials to listen with: TLS (optionally requiring client certs) or insecure. Refuses an
// insecure non-loopback listen address unless allow_insecure_remote.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const SecurityConfig& config, const std::string& listen_address);

// Decides who is calling. Thread-safe; tokens can be re-read (SIGHUP) while serving.
class Authenticator {
 public:
  static absl::StatusOr<std::unique_ptr<Authenticator>> Create(const SecurityConfig& config);

  // The caller's identity, or UNAUTHENTICATED with a message saying what is missing.
  // "anonymous" when no authentication is configured.
  absl::StatusOr<std::string> Identify(const grpc::ServerContextBase& context) const;

  // Re-reads the tokens file; on error the previous tokens stay in force.
  absl::Status ReloadTokens();

  bool authentication_enabled() const;

 private:
  Authenticator() = default;
  SecurityConfig config_;
  mutable std::mutex mu_;
  std::unordered_map<std::string, std::string> identity_by_token_;  // guarded by mu_
};

}  // namespace haustra::server
