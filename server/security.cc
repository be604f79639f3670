// Transport security and caller identity (issue 5). See security.h for the rules.
#include "server/security.h"

#include <arpa/inet.h>
#include <grpc/grpc_security_constants.h>
#include <grpcpp/security/auth_context.h>
#include <grpcpp/security/server_credentials.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"
#include "net/address.h"

namespace haustra::server {
namespace {

absl::StatusOr<std::string> ReadWholeFile(const std::string& path, absl::string_view what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::NotFoundError(absl::StrCat("cannot read ", what, " '", path, "'"));
  }
  std::ostringstream contents;
  contents << in.rdbuf();
  if (in.bad()) {
    return absl::DataLossError(absl::StrCat("error while reading ", what, " '", path, "'"));
  }
  return contents.str();
}

absl::Status CheckReadableFile(const std::string& path, absl::string_view what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " '", path, "' does not exist or is not a regular file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::PermissionDeniedError(absl::StrCat("cannot open ", what, " '", path, "'"));
  return absl::OkStatus();
}

// Compares two secrets in time that depends only on their lengths' maximum, never on where
// they first differ.
bool ConstantTimeEquals(absl::string_view a, absl::string_view b) {
  const size_t n = std::max(a.size(), b.size());
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(x ^ y);
  }
  // Prevent the compiler from turning the loop into an early-exit comparison.
  volatile unsigned char result = diff;
  return result == 0;
}

}  // namespace

absl::Status SecurityConfig::Validate() const {
  if (tls_cert_file.empty() != tls_key_file.empty()) {
    return absl::InvalidArgumentError(
        "TLS needs both a certificate and a key file (--tls-cert and --tls-key)");
  }
  if (!tls_client_ca_file.empty() && tls_cert_file.empty()) {
    return absl::InvalidArgumentError(
        "a client CA (mutual TLS) needs server TLS too: set --tls-cert and --tls-key");
  }
  if (!tls_cert_file.empty()) {
    if (auto s = CheckReadableFile(tls_cert_file, "TLS certificate file"); !s.ok()) return s;
    if (auto s = CheckReadableFile(tls_key_file, "TLS key file"); !s.ok()) return s;
  }
  if (!tls_client_ca_file.empty()) {
    if (auto s = CheckReadableFile(tls_client_ca_file, "TLS client CA file"); !s.ok()) return s;
  }
  if (!tokens_file.empty()) {
    if (auto s = CheckReadableFile(tokens_file, "tokens file"); !s.ok()) return s;
  }
  return absl::OkStatus();
}

bool IsLoopbackAddress(const std::string& host_port) { return net::IsLoopbackAddress(host_port); }

std::string DescribeTransport(const SecurityConfig& config, const std::string& listen_address) {
  if (!config.tls_cert_file.empty()) {
    std::string mode =
        config.tls_client_ca_file.empty()
            ? "TLS"
            : (config.tokens_file.empty() ? "mutual TLS (client certificate required)"
                                          : "TLS, client certificate or bearer token");
    if (config.tls_client_ca_file.empty() && !config.tokens_file.empty())
      mode += " + bearer tokens";
    return absl::StrCat("listening on ", listen_address, " with ", mode);
  }
  std::string line = absl::StrCat("listening on ", listen_address, " in PLAIN TEXT");
  if (!config.tokens_file.empty()) absl::StrAppend(&line, " with bearer tokens");
  if (!IsLoopbackAddress(listen_address)) {
    absl::StrAppend(&line,
                    " on a non-loopback address (allowed by allow_insecure_remote): frames and "
                    "credentials cross the network unencrypted");
  }
  return line;
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const SecurityConfig& config, const std::string& listen_address) {
  if (auto s = config.Validate(); !s.ok()) return s;
  if (config.tls_cert_file.empty()) {
    if (!IsLoopbackAddress(listen_address) && !config.allow_insecure_remote) {
      return absl::FailedPreconditionError(
          absl::StrCat("refusing to listen in plain text on non-loopback address '", listen_address,
                       "': configure TLS (--tls-cert/--tls-key) or allow it explicitly "
                       "(--allow-insecure-remote)"));
    }
    return grpc::InsecureServerCredentials();
  }
  auto cert = ReadWholeFile(config.tls_cert_file, "TLS certificate file");
  if (!cert.ok()) return cert.status();
  auto key = ReadWholeFile(config.tls_key_file, "TLS key file");
  if (!key.ok()) return key.status();
  if (!absl::StrContains(*cert, "-----BEGIN CERTIFICATE-----")) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", config.tls_cert_file, "' is not a PEM certificate"));
  }
  if (!absl::StrContains(*key, "PRIVATE KEY-----")) {
    return absl::InvalidArgumentError(
        absl::StrCat("'", config.tls_key_file, "' is not a PEM private key"));
  }
  grpc::SslServerCredentialsOptions options;
  options.pem_key_cert_pairs.push_back({std::move(*key), std::move(*cert)});
  if (config.tls_client_ca_file.empty()) {
    options.client_certificate_request = GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE;
  } else {
    auto ca = ReadWholeFile(config.tls_client_ca_file, "TLS client CA file");
    if (!ca.ok()) return ca.status();
    if (!absl::StrContains(*ca, "-----BEGIN CERTIFICATE-----")) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", config.tls_client_ca_file, "' is not a PEM CA certificate"));
    }
    options.pem_root_certs = std::move(*ca);
    // With tokens as well, a certificate is optional (a token may stand in for it) but is
    // always verified against the CA when presented.
    options.client_certificate_request =
        config.tokens_file.empty() ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                                   : GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(options);
}

absl::StatusOr<std::unordered_map<std::string, std::string>> ParseTokens(
    absl::string_view contents) {
  std::unordered_map<std::string, std::string> identity_by_token;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(contents, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line.front() == '#') continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    // A field starting with '#' begins a trailing comment.
    for (size_t i = 0; i < fields.size(); ++i) {
      if (fields[i].front() == '#') {
        fields.resize(i);
        break;
      }
    }
    // Messages name the line, never the token.
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat("tokens file line ", line_number,
                                                     ": expected 'token identity', got ",
                                                     fields.size(), " fields"));
    }
    if (fields[0].size() < kMinTokenLength) {
      return absl::InvalidArgumentError(absl::StrCat("tokens file line ", line_number,
                                                     ": token shorter than ", kMinTokenLength,
                                                     " characters"));
    }
    if (!identity_by_token.emplace(std::string(fields[0]), std::string(fields[1])).second) {
      return absl::InvalidArgumentError(
          absl::StrCat("tokens file line ", line_number, ": duplicate token"));
    }
  }
  if (identity_by_token.empty()) {
    return absl::InvalidArgumentError("tokens file holds no tokens");
  }
  return identity_by_token;
}

absl::StatusOr<std::unique_ptr<Authenticator>> Authenticator::Create(const SecurityConfig& config) {
  if (auto s = config.Validate(); !s.ok()) return s;
  std::unique_ptr<Authenticator> authenticator(new Authenticator());
  authenticator->config_ = config;
  if (!config.tokens_file.empty()) {
    if (auto s = authenticator->ReloadTokens(); !s.ok()) return s;
  }
  return authenticator;
}

bool Authenticator::authentication_enabled() const {
  return !config_.tokens_file.empty() || !config_.tls_client_ca_file.empty();
}

absl::Status Authenticator::ReloadTokens() {
  if (config_.tokens_file.empty()) {
    return absl::FailedPreconditionError("no tokens file configured");
  }
  auto contents = ReadWholeFile(config_.tokens_file, "tokens file");
  if (!contents.ok()) return contents.status();
  auto parsed = ParseTokens(*contents);
  if (!parsed.ok()) {
    return absl::Status(parsed.status().code(),
                        absl::StrCat("'", config_.tokens_file, "': ", parsed.status().message(),
                                     " (previous tokens stay in force)"));
  }
  std::lock_guard<std::mutex> lock(mu_);
  identity_by_token_ = std::move(*parsed);
  return absl::OkStatus();
}

size_t Authenticator::token_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  return identity_by_token_.size();
}

std::optional<std::string> PeerCertificateSubject(const grpc::AuthContext& auth_context) {
  if (!auth_context.IsPeerAuthenticated()) return std::nullopt;
  for (const char* property : {GRPC_X509_SUBJECT_PROPERTY_NAME, GRPC_X509_CN_PROPERTY_NAME}) {
    std::vector<grpc::string_ref> values = auth_context.FindPropertyValues(property);
    if (!values.empty() && values.front().size() > 0) {
      return std::string(values.front().data(), values.front().size());
    }
  }
  return std::nullopt;
}

absl::StatusOr<std::string> Authenticator::Identify(const grpc::ServerContextBase& context) const {
  if (!authentication_enabled()) return std::string(kAnonymousIdentity);

  // Rule 1: a bearer token, when the request carries one, decides alone.
  if (!config_.tokens_file.empty()) {
    const auto& metadata = context.client_metadata();
    const auto range = metadata.equal_range("authorization");
    if (range.first != range.second) {
      if (std::next(range.first) != range.second) {
        return absl::UnauthenticatedError("more than one authorization header");
      }
      absl::string_view value(range.first->second.data(), range.first->second.size());
      value = absl::StripAsciiWhitespace(value);
      constexpr absl::string_view kScheme = "bearer ";
      if (value.size() <= kScheme.size() ||
          !absl::EqualsIgnoreCase(value.substr(0, kScheme.size()), kScheme)) {
        return absl::UnauthenticatedError("authorization header is not 'Bearer <token>'");
      }
      const absl::string_view token =
          absl::StripLeadingAsciiWhitespace(value.substr(kScheme.size()));
      std::lock_guard<std::mutex> lock(mu_);
      const std::string* identity = nullptr;
      // Visit every entry, whatever matches, so that timing says nothing about the tokens.
      for (const auto& [known, who] : identity_by_token_) {
        if (ConstantTimeEquals(known, token)) identity = &who;
      }
      if (identity == nullptr) return absl::UnauthenticatedError("unknown bearer token");
      return *identity;
    }
  }

  // Rule 2: a client certificate verified against the client CA.
  if (!config_.tls_client_ca_file.empty()) {
    const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
    if (auth != nullptr) {
      if (std::optional<std::string> subject = PeerCertificateSubject(*auth)) return *subject;
    }
  }

  if (!config_.tokens_file.empty() && !config_.tls_client_ca_file.empty()) {
    return absl::UnauthenticatedError(
        "no credentials: send 'authorization: Bearer <token>' or a client certificate");
  }
  if (!config_.tokens_file.empty()) {
    return absl::UnauthenticatedError("no credentials: send 'authorization: Bearer <token>'");
  }
  return absl::UnauthenticatedError("no verified client certificate");
}

absl::StatusOr<std::unique_ptr<TokenReloader>> TokenReloader::Start(Authenticator* authenticator,
                                                                    Callback on_reload) {
  if (authenticator == nullptr) return absl::InvalidArgumentError("no authenticator");
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGHUP);
  if (int rc = pthread_sigmask(SIG_BLOCK, &set, nullptr); rc != 0) {
    return absl::InternalError(absl::StrCat("pthread_sigmask failed: error ", rc));
  }
  std::unique_ptr<TokenReloader> reloader(new TokenReloader());
  reloader->authenticator_ = authenticator;
  reloader->on_reload_ = std::move(on_reload);
  reloader->thread_ = std::thread([r = reloader.get()] { r->Run(); });
  return reloader;
}

void TokenReloader::Run() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGHUP);
  while (true) {
    int signal_number = 0;
    if (sigwait(&set, &signal_number) != 0) continue;
    if (stop_.load()) return;
    const absl::Status status = authenticator_->ReloadTokens();
    if (on_reload_) on_reload_(status, authenticator_->token_count());
  }
}

TokenReloader::~TokenReloader() {
  if (!thread_.joinable()) return;
  stop_.store(true);
  // Wake the waiting thread with a SIGHUP aimed at it alone (blocked there, so sigwait takes it).
  pthread_kill(thread_.native_handle(), SIGHUP);
  thread_.join();
}

}  // namespace haustra::server
