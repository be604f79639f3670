// Transport security and caller identity for the Haustra server (issue 5).
// CONTRACT shared by server/ (which calls it) and the security implementation (security.cc).
//
// Identity: with mutual TLS, the client certificate's subject; with bearer tokens, the identity
// the tokens file maps the token to; with neither configured, every caller is "anonymous".
//
// Rules when both a client CA and a tokens file are configured ("either suffices"):
//  - the TLS handshake asks for a client certificate but does not require one; a certificate
//    that is presented must chain to the client CA or the handshake fails;
//  - a request that carries "authorization: Bearer <token>" is decided by the token alone: an
//    unknown token is UNAUTHENTICATED even when a valid certificate was presented (bad
//    credentials are never silently replaced by others);
//  - otherwise the verified certificate's subject is the identity;
//  - neither -> UNAUTHENTICATED.
// With only a client CA, the handshake requires a verified certificate. With only tokens, every
// request needs a known token. Identities from both sources share one namespace: a token mapped
// to "CN=alice" is the same caller as the certificate with subject "CN=alice".
// Tokens file: one "token identity" per line; blank lines and '#' comments (whole lines, or
// after the two fields) are ignored; tokens have at least kMinTokenLength characters, no
// duplicates. Error messages never contain a token.
#pragma once

#include <grpcpp/security/auth_context.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_context.h>

#include <atomic>
#include <cstddef>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_map>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace haustra::server {

// Environment names (server/main.cc; deploy/ uses them): the server's certificate and key are
// HAUSTRA_SERVER_TLS_CERT and HAUSTRA_SERVER_TLS_KEY — deliberately NOT the client's
// HAUSTRA_TLS_CERT / HAUSTRA_TLS_KEY (client/credentials.h): `haustra health` runs as the
// container's HEALTHCHECK with the server's environment and must not present the server's key
// as a client certificate. Then HAUSTRA_TLS_CLIENT_CA, HAUSTRA_TOKENS_FILE,
// HAUSTRA_ALLOW_INSECURE_REMOTE=1. SIGHUP: see TokenReloader below.
struct SecurityConfig {
  std::string tls_cert_file;       // PEM server certificate chain; empty = no TLS
  std::string tls_key_file;        // PEM private key
  std::string tls_client_ca_file;  // PEM CA: when set, clients must present a certificate (mTLS)
  std::string tokens_file;         // "token identity" per line ('#' comments); empty = no tokens
  bool allow_insecure_remote = false;  // allow plain text on non-loopback addresses
  absl::Status Validate() const;       // files exist and pair up (cert with key)
};

// The identity of every caller when no authentication is configured.
inline constexpr absl::string_view kAnonymousIdentity = "anonymous";
// Shortest token the tokens file accepts (a guessable token is no authentication).
inline constexpr size_t kMinTokenLength = 16;

// True for 127.0.0.0/8, ::1, localhost (with any port).
// Also accepts "[::1]:port", "::ffff:127.x.y.z", gRPC's "ipv4:"/"ipv6:" prefixes, and
// "unix:"/"unix-abstract:" sockets (local by construction). "0.0.0.0", "[::]", "" are not.
bool IsLoopbackAddress(const std::string& host_port);

// One line for the server's start-up log saying how it listens (TLS / mTLS / tokens / plain
// text), with an explicit warning for plain text on a non-loopback address. Names no secret.
std::string DescribeTransport(const SecurityConfig& config, const std::string& listen_address);

// Parses a tokens file's contents (format above) into token -> identity.
absl::StatusOr<std::unordered_map<std::string, std::string>> ParseTokens(
    absl::string_view contents);

// The verified peer certificate's subject ("x509_subject", falling back to the common name),
// or nullopt when the peer presented no verified certificate.
std::optional<std::string> PeerCertificateSubject(const grpc::AuthContext& auth_context);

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

  // Number of tokens in force (for logs after a reload; never the tokens themselves).
  size_t token_count() const;

 private:
  Authenticator() = default;
  SecurityConfig config_;
  mutable std::mutex mu_;
  std::unordered_map<std::string, std::string> identity_by_token_;  // guarded by mu_
};

// Re-reads an Authenticator's tokens on SIGHUP, in a thread it owns: no signal handler and no
// global state. Start() blocks SIGHUP in the calling thread and a private thread waits for it
// with sigwait(). Call Start() in main() BEFORE any other thread exists (gRPC server, worker
// pool, spdlog's async logger), so that every later thread inherits the blocked mask; otherwise
// a SIGHUP delivered to one of those threads would terminate the process.
// on_reload runs on the reloader's thread after each attempt, with ReloadTokens()'s status and
// the number of tokens in force (log it; never log the tokens).
class TokenReloader {
 public:
  using Callback = std::function<void(const absl::Status& status, size_t token_count)>;
  static absl::StatusOr<std::unique_ptr<TokenReloader>> Start(Authenticator* authenticator,
                                                              Callback on_reload);
  ~TokenReloader();  // stops the thread and joins it
  TokenReloader(const TokenReloader&) = delete;
  TokenReloader& operator=(const TokenReloader&) = delete;

 private:
  TokenReloader() = default;
  void Run();
  Authenticator* authenticator_ = nullptr;
  Callback on_reload_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace haustra::server
