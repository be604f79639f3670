// Client-side transport security and credentials for the `haustra` CLI and any C++ client of
// the Haustra server (issue 5): TLS with a CA file, a client certificate (mutual TLS), a bearer
// token. Flags win over the environment (HAUSTRA_TLS_CA, HAUSTRA_TLS_CERT, HAUSTRA_TLS_KEY,
// HAUSTRA_TLS_SERVER_NAME, HAUSTRA_TLS, HAUSTRA_TOKEN).
#pragma once

#include <grpcpp/channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra::client {

struct ClientSecurityOptions {
  // PEM CA bundle that the server's certificate must chain to. Setting it turns TLS on.
  std::string tls_ca;
  // PEM client certificate chain and private key, for servers that require mutual TLS. Both or
  // neither; setting them turns TLS on (with the system's roots when tls_ca is empty).
  std::string tls_cert;
  std::string tls_key;
  // Name to check the server certificate against instead of the target's host, e.g. when a
  // health check dials 127.0.0.1 but the certificate names the service's DNS name.
  std::string tls_server_name;
  // TLS with the system's root certificates even without tls_ca / tls_cert.
  bool use_tls = false;
  // Bearer token sent as "authorization: Bearer <token>" on every call. "@PATH" reads it from
  // a file (keeps it out of `ps` and shell history; so does HAUSTRA_TOKEN).
  std::string token;

  bool tls_enabled() const { return use_tls || !tls_ca.empty() || !tls_cert.empty(); }
  // Certificate and key pair up, files exist, TLS-only options come with TLS.
  absl::Status Validate() const;
};

// True for 127.0.0.0/8, ::1, localhost, unix sockets (any port): where plain text stays on the
// machine. Same rule as server::IsLoopbackAddress.
bool IsLoopbackTarget(const std::string& target);

// Looks up an environment variable; nullopt when unset. Injected so tests need no real env.
using EnvironmentLookup = std::function<std::optional<std::string>(const std::string& name)>;
// Reads the process environment (std::getenv).
std::optional<std::string> ProcessEnvironment(const std::string& name);

// Fills every empty field of `options` from HAUSTRA_* variables; fields already set win.
// HAUSTRA_TLS_SERVER_NAME is taken only when TLS is on (by flags or environment).
ClientSecurityOptions WithEnvironmentFallbacks(
    ClientSecurityOptions options, const EnvironmentLookup& lookup = ProcessEnvironment);

// Channel credentials to reach `target`: TLS (CA, optional client certificate) when
// tls_enabled(), with the token as call credentials; plain text otherwise. gRPC never sends
// call credentials over plain text, so with a token and no TLS this refuses a non-loopback
// target (FAILED_PRECONDITION) and, for a loopback target, returns plain-text credentials
// WITHOUT the token: use CreateChannel, which then attaches it by an interceptor.
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientSecurityOptions& options, const std::string& target);

// The channel every command should use: credentials as above, the token on every call, the
// TLS server-name override applied. Errors name the file or option at fault, never the token.
absl::StatusOr<std::shared_ptr<grpc::Channel>> CreateChannel(
    const std::string& target, const ClientSecurityOptions& options,
    grpc::ChannelArguments args = grpc::ChannelArguments());

}  // namespace haustra::client
