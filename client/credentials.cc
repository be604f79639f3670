// Client-side credentials (issue 5). See credentials.h.
#include "client/credentials.h"

#include <arpa/inet.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/support/client_interceptor.h>
#include <grpcpp/support/interceptor.h>
#include <netinet/in.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"
#include "net/address.h"

namespace haustra::client {
namespace {

absl::StatusOr<std::string> ReadWholeFile(const std::string& path, absl::string_view what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::NotFoundError(
        absl::StrCat(what, " '", path, "' does not exist or is not a regular file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::PermissionDeniedError(absl::StrCat("cannot open ", what, " '", path, "'"));
  std::ostringstream contents;
  contents << in.rdbuf();
  return contents.str();
}

// The token itself, reading "@PATH" from a file.
absl::StatusOr<std::string> ResolveToken(const std::string& token) {
  if (!absl::StartsWith(token, "@")) return token;
  auto contents = ReadWholeFile(token.substr(1), "token file");
  if (!contents.ok()) return contents.status();
  std::string resolved(absl::StripAsciiWhitespace(*contents));
  if (resolved.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("token file '", token.substr(1), "' is empty"));
  }
  return resolved;
}

absl::Status CheckToken(absl::string_view token) {
  for (char c : token) {
    if (c <= ' ' || c > '~') {
      return absl::InvalidArgumentError("bearer token contains whitespace or non-ASCII characters");
    }
  }
  return absl::OkStatus();
}

// Adds "authorization: Bearer <token>" to every call's initial metadata. Used for plain text
// to a loopback server, where gRPC would drop call credentials.
class BearerInterceptor : public grpc::experimental::Interceptor {
 public:
  explicit BearerInterceptor(std::shared_ptr<const std::string> header)
      : header_(std::move(header)) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      methods->GetSendInitialMetadata()->emplace("authorization", *header_);
    }
    methods->Proceed();
  }

 private:
  std::shared_ptr<const std::string> header_;  // shared: a call may outlive its channel
};

class BearerInterceptorFactory : public grpc::experimental::ClientInterceptorFactoryInterface {
 public:
  explicit BearerInterceptorFactory(const std::string& token)
      : header_(std::make_shared<const std::string>(absl::StrCat("Bearer ", token))) {}
  grpc::experimental::Interceptor* CreateClientInterceptor(
      grpc::experimental::ClientRpcInfo* info) override {
    return new BearerInterceptor(header_);
  }

 private:
  std::shared_ptr<const std::string> header_;
};

}  // namespace

bool IsLoopbackTarget(const std::string& target) { return net::IsLoopbackAddress(target); }

absl::Status ClientSecurityOptions::Validate() const {
  if (tls_cert.empty() != tls_key.empty()) {
    return absl::InvalidArgumentError(
        "a client certificate needs its key and vice versa (--tls-cert with --tls-key)");
  }
  if (!tls_server_name.empty() && !tls_enabled()) {
    return absl::InvalidArgumentError("--tls-server-name needs TLS (--tls-ca or --tls)");
  }
  for (const auto& [path, what] :
       {std::pair{tls_ca, "TLS CA file"}, std::pair{tls_cert, "TLS client certificate file"},
        std::pair{tls_key, "TLS client key file"}}) {
    if (path.empty()) continue;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, " '", path, "' does not exist or is not a regular file"));
    }
  }
  return absl::OkStatus();
}

std::optional<std::string> ProcessEnvironment(const std::string& name) {
  const char* value = std::getenv(name.c_str());
  if (value == nullptr) return std::nullopt;
  return std::string(value);
}

ClientSecurityOptions WithEnvironmentFallbacks(ClientSecurityOptions options,
                                               const EnvironmentLookup& lookup) {
  auto fill = [&lookup](std::string& field, const char* name) {
    if (!field.empty()) return;
    if (std::optional<std::string> value = lookup(name); value && !value->empty()) {
      field = *value;
    }
  };
  fill(options.tls_ca, "HAUSTRA_TLS_CA");
  fill(options.tls_cert, "HAUSTRA_TLS_CERT");
  fill(options.tls_key, "HAUSTRA_TLS_KEY");
  fill(options.token, "HAUSTRA_TOKEN");
  if (!options.use_tls) {
    if (std::optional<std::string> value = lookup("HAUSTRA_TLS")) {
      const std::string v = absl::AsciiStrToLower(*value);
      options.use_tls = v == "1" || v == "true" || v == "yes" || v == "on";
    }
  }
  // A server name from the environment only matters with TLS: a container may set it for its
  // TLS health check while a plain-text deployment clears HAUSTRA_TLS_CA.
  if (options.tls_enabled()) fill(options.tls_server_name, "HAUSTRA_TLS_SERVER_NAME");
  return options;
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientSecurityOptions& options, const std::string& target) {
  if (auto s = options.Validate(); !s.ok()) return s;
  std::string token;
  if (!options.token.empty()) {
    auto resolved = ResolveToken(options.token);
    if (!resolved.ok()) return resolved.status();
    token = std::move(*resolved);
    if (auto s = CheckToken(token); !s.ok()) return s;
  }
  if (!options.tls_enabled()) {
    if (!token.empty() && !IsLoopbackTarget(target)) {
      return absl::FailedPreconditionError(
          absl::StrCat("refusing to send a bearer token in plain text to '", target,
                       "': use TLS (--tls-ca or --tls)"));
    }
    return grpc::InsecureChannelCredentials();
  }
  grpc::SslCredentialsOptions ssl;
  if (!options.tls_ca.empty()) {
    auto ca = ReadWholeFile(options.tls_ca, "TLS CA file");
    if (!ca.ok()) return ca.status();
    if (!absl::StrContains(*ca, "-----BEGIN CERTIFICATE-----")) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", options.tls_ca, "' is not a PEM CA certificate"));
    }
    ssl.pem_root_certs = std::move(*ca);
  }
  if (!options.tls_cert.empty()) {
    auto cert = ReadWholeFile(options.tls_cert, "TLS client certificate file");
    if (!cert.ok()) return cert.status();
    auto key = ReadWholeFile(options.tls_key, "TLS client key file");
    if (!key.ok()) return key.status();
    if (!absl::StrContains(*cert, "-----BEGIN CERTIFICATE-----")) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", options.tls_cert, "' is not a PEM certificate"));
    }
    if (!absl::StrContains(*key, "PRIVATE KEY-----")) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", options.tls_key, "' is not a PEM private key"));
    }
    ssl.pem_cert_chain = std::move(*cert);
    ssl.pem_private_key = std::move(*key);
  }
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::SslCredentials(ssl);
  if (credentials == nullptr) return absl::InternalError("gRPC refused the TLS options");
  if (!token.empty()) {
    credentials =
        grpc::CompositeChannelCredentials(credentials, grpc::AccessTokenCredentials(token));
    if (credentials == nullptr) return absl::InternalError("cannot attach the bearer token");
  }
  return credentials;
}

absl::StatusOr<std::shared_ptr<grpc::Channel>> CreateChannel(const std::string& target,
                                                             const ClientSecurityOptions& options,
                                                             grpc::ChannelArguments args) {
  auto credentials = MakeChannelCredentials(options, target);
  if (!credentials.ok()) return credentials.status();
  if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  if (options.tls_enabled() || options.token.empty()) {
    return grpc::CreateCustomChannel(target, *credentials, args);
  }
  // Plain text to loopback with a token: gRPC drops call credentials on insecure channels, so
  // an interceptor adds the header instead.
  auto token = ResolveToken(options.token);
  if (!token.ok()) return token.status();
  std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>> factories;
  factories.push_back(std::make_unique<BearerInterceptorFactory>(*token));
  return grpc::experimental::CreateCustomChannelWithInterceptors(target, *credentials, args,
                                                                 std::move(factories));
}

}  // namespace haustra::client
