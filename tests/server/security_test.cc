// Transport security and caller identity (issue 5): real gRPC servers on 127.0.0.1:0 with TLS,
// mutual TLS and bearer tokens, certificates made at test time with openssl
// (tests/server/make_test_certs.sh), clients built with client/credentials.h.
#include "server/security.h"

#include <gmock/gmock.h>
#include <grpcpp/generic/async_generic_service.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "client/credentials.h"

namespace haustra::server {
namespace {

namespace fs = std::filesystem;
using client::ClientSecurityOptions;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kAliceToken[] = "alice-token-0123456789abcdef";
constexpr char kBobToken[] = "bob-token-0123456789abcdef";
constexpr char kCarolToken[] = "carol-token-0123456789abcdef";

void WriteFile(const fs::path& path, const std::string& contents) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << contents;
  ASSERT_TRUE(out.good()) << path;
}

// A throwaway PKI (and room for tokens files) in a fresh temporary folder, removed afterwards.
class Pki {
 public:
  Pki() {
    std::string pattern = (fs::temp_directory_path() / "haustra-security-test-XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) {
      ADD_FAILURE() << "mkdtemp failed";
      return;
    }
    dir_ = pattern;
    const std::string command =
        absl::StrCat("bash '", HAUSTRA_SOURCE_DIR, "/tests/server/make_test_certs.sh' '",
                     dir_.string(), "' > /dev/null");
    if (std::system(command.c_str()) != 0 || !fs::exists(dir_ / "client.crt")) {
      ADD_FAILURE() << "making test certificates with openssl failed: " << command;
    }
  }
  ~Pki() {
    std::error_code ec;
    if (!dir_.empty()) fs::remove_all(dir_, ec);
  }
  Pki(const Pki&) = delete;
  Pki& operator=(const Pki&) = delete;
  std::string operator()(const std::string& name) const { return (dir_ / name).string(); }

 private:
  fs::path dir_;
};

// Answers every method with the caller's identity, or with Identify()'s error.
class WhoAmIService : public grpc::CallbackGenericService {
 public:
  explicit WhoAmIService(const Authenticator* authenticator) : authenticator_(authenticator) {}

  grpc::ServerGenericBidiReactor* CreateReactor(
      grpc::GenericCallbackServerContext* context) override {
    class Reactor : public grpc::ServerGenericBidiReactor {
     public:
      Reactor(grpc::GenericCallbackServerContext* context, const Authenticator* authenticator) {
        absl::StatusOr<std::string> identity = authenticator->Identify(*context);
        if (!identity.ok()) {
          Finish(grpc::Status(static_cast<grpc::StatusCode>(identity.status().code()),
                              std::string(identity.status().message())));
          return;
        }
        grpc::Slice slice(*identity);
        response_ = grpc::ByteBuffer(&slice, 1);
        StartWriteAndFinish(&response_, grpc::WriteOptions(), grpc::Status::OK);
      }
      void OnDone() override { delete this; }

     private:
      grpc::ByteBuffer response_;
    };
    return new Reactor(context, authenticator_);
  }

 private:
  const Authenticator* authenticator_;
};

struct TestServer {
  std::unique_ptr<Authenticator> authenticator;
  std::unique_ptr<WhoAmIService> service;
  std::unique_ptr<grpc::Server> server;
  int port = 0;
  std::string target() const { return absl::StrCat("127.0.0.1:", port); }
};

absl::StatusOr<std::unique_ptr<TestServer>> StartServer(const SecurityConfig& config) {
  auto test_server = std::make_unique<TestServer>();
  auto authenticator = Authenticator::Create(config);
  if (!authenticator.ok()) return authenticator.status();
  test_server->authenticator = std::move(*authenticator);
  auto credentials = MakeServerCredentials(config, "127.0.0.1:0");
  if (!credentials.ok()) return credentials.status();
  test_server->service = std::make_unique<WhoAmIService>(test_server->authenticator.get());
  grpc::ServerBuilder builder;
  builder.AddListeningPort("127.0.0.1:0", *credentials, &test_server->port);
  builder.RegisterCallbackGenericService(test_server->service.get());
  test_server->server = builder.BuildAndStart();
  if (test_server->server == nullptr) return absl::InternalError("BuildAndStart failed");
  return test_server;
}

// One unary call; the identity the server saw, or the call's status.
absl::StatusOr<std::string> WhoAmI(const std::string& target, const ClientSecurityOptions& options,
                                   const std::string& raw_authorization = "") {
  auto channel = client::CreateChannel(target, options);
  if (!channel.ok()) return channel.status();
  grpc::GenericStub stub(*channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  if (!raw_authorization.empty()) context.AddMetadata("authorization", raw_authorization);
  grpc::Slice slice(std::string("?"));
  grpc::ByteBuffer request(&slice, 1);
  grpc::ByteBuffer response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/haustra.test.WhoAmI/Call", grpc::StubOptions(), &request, &response,
                 [&done](grpc::Status status) { done.set_value(std::move(status)); });
  const grpc::Status status = done.get_future().get();
  if (!status.ok()) {
    return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
  }
  std::vector<grpc::Slice> slices;
  if (!response.Dump(&slices).ok()) return absl::InternalError("bad response");
  std::string identity;
  for (const auto& s : slices) identity.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return identity;
}

ClientSecurityOptions TrustingClient(const Pki& pki) {
  ClientSecurityOptions options;
  options.tls_ca = pki("ca.crt");
  return options;
}

ClientSecurityOptions AliceClient(const Pki& pki) {
  ClientSecurityOptions options = TrustingClient(pki);
  options.tls_cert = pki("client.crt");
  options.tls_key = pki("client.key");
  return options;
}

ClientSecurityOptions ImpostorClient(const Pki& pki) {  // CN=alice, but from another CA
  ClientSecurityOptions options = TrustingClient(pki);
  options.tls_cert = pki("foreign.crt");
  options.tls_key = pki("foreign.key");
  return options;
}

SecurityConfig TlsConfig(const Pki& pki) {
  SecurityConfig config;
  config.tls_cert_file = pki("server.crt");
  config.tls_key_file = pki("server.key");
  return config;
}

SecurityConfig MtlsConfig(const Pki& pki) {
  SecurityConfig config = TlsConfig(pki);
  config.tls_client_ca_file = pki("ca.crt");
  return config;
}

std::string TokensFile(const Pki& pki, const std::string& name, const std::string& contents) {
  const std::string path = pki(name);
  WriteFile(path, contents);
  return path;
}

std::string TwoTokens() {
  return absl::StrCat("# token identity\n", kAliceToken, " alice\n\n", kBobToken,
                      "\tbob   # a trailing comment\n");
}

class SecurityTest : public ::testing::Test {
 protected:
  Pki pki;
};

// ---------------------------------------------------------------------------------------------
// Addresses and configuration

TEST(IsLoopbackAddressTest, RecognisesLoopbackForms) {
  for (const std::string address :
       {"127.0.0.1:50051", "127.8.9.10:1", "localhost:0", "LOCALHOST", "localhost", "[::1]:50051",
        "::1", "ipv4:127.0.0.1:5", "ipv6:[::1]:5", "unix:/tmp/haustra.sock",
        "[::ffff:127.0.0.1]:1"}) {
    EXPECT_TRUE(IsLoopbackAddress(address)) << address;
    EXPECT_TRUE(client::IsLoopbackTarget(address)) << address;
  }
}

TEST(IsLoopbackAddressTest, RejectsEverythingElse) {
  for (const std::string address :
       {"0.0.0.0:50051", "[::]:50051", "::", "10.0.0.1:50051", "192.168.1.2", "128.0.0.1:1",
        "example.com:443", "localhost.example.com:1", "", "[::1", "[::ffff:10.0.0.1]:1",
        "haustra:50051"}) {
    EXPECT_FALSE(IsLoopbackAddress(address)) << address;
    EXPECT_FALSE(client::IsLoopbackTarget(address)) << address;
  }
}

TEST_F(SecurityTest, ConfigValidateChecksPairsAndFiles) {
  EXPECT_TRUE(SecurityConfig().Validate().ok());
  EXPECT_TRUE(TlsConfig(pki).Validate().ok());
  EXPECT_TRUE(MtlsConfig(pki).Validate().ok());

  SecurityConfig cert_only = TlsConfig(pki);
  cert_only.tls_key_file.clear();
  EXPECT_EQ(cert_only.Validate().code(), absl::StatusCode::kInvalidArgument);

  SecurityConfig ca_without_tls;
  ca_without_tls.tls_client_ca_file = pki("ca.crt");
  EXPECT_EQ(ca_without_tls.Validate().code(), absl::StatusCode::kInvalidArgument);

  SecurityConfig missing = TlsConfig(pki);
  missing.tls_key_file = pki("no-such.key");
  EXPECT_THAT(missing.Validate().message(), HasSubstr("no-such.key"));

  SecurityConfig missing_tokens;
  missing_tokens.tokens_file = pki("no-such-tokens");
  EXPECT_FALSE(missing_tokens.Validate().ok());
}

TEST_F(SecurityTest, CredentialsRefusesPlainTextOffLoopbackUnlessAllowed) {
  SecurityConfig plain;
  EXPECT_TRUE(MakeServerCredentials(plain, "127.0.0.1:50051").ok());
  EXPECT_TRUE(MakeServerCredentials(plain, "[::1]:50051").ok());
  for (const std::string address : {"0.0.0.0:50051", "[::]:50051", "10.1.2.3:50051"}) {
    auto refused = MakeServerCredentials(plain, address);
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kFailedPrecondition) << address;
    EXPECT_THAT(refused.status().message(), HasSubstr("--allow-insecure-remote"));
  }
  plain.allow_insecure_remote = true;
  EXPECT_TRUE(MakeServerCredentials(plain, "0.0.0.0:50051").ok());
  // TLS may listen anywhere.
  EXPECT_TRUE(MakeServerCredentials(TlsConfig(pki), "0.0.0.0:50051").ok());
}

TEST_F(SecurityTest, CredentialsRejectsFilesThatAreNotPem) {
  SecurityConfig config = TlsConfig(pki);
  config.tls_cert_file = TokensFile(pki, "not-a-cert.pem", "hello\n");
  EXPECT_EQ(MakeServerCredentials(config, "127.0.0.1:0").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(SecurityTest, DescribeSaysPlainTextAndWarnsOffLoopback) {
  SecurityConfig plain;
  EXPECT_THAT(DescribeTransport(plain, "127.0.0.1:50051"), HasSubstr("PLAIN TEXT"));
  EXPECT_THAT(DescribeTransport(plain, "127.0.0.1:50051"), Not(HasSubstr("unencrypted")));
  plain.allow_insecure_remote = true;
  EXPECT_THAT(DescribeTransport(plain, "0.0.0.0:50051"), HasSubstr("unencrypted"));
  EXPECT_THAT(DescribeTransport(MtlsConfig(pki), "0.0.0.0:50051"), HasSubstr("mutual TLS"));
  SecurityConfig tokens = TlsConfig(pki);
  tokens.tokens_file = TokensFile(pki, "describe-tokens", TwoTokens());
  const std::string line = DescribeTransport(tokens, "0.0.0.0:50051");
  EXPECT_THAT(line, HasSubstr("bearer tokens"));
  EXPECT_THAT(line, Not(HasSubstr(kAliceToken)));
}

TEST(ParseTokensTest, ReadsTokensAndIdentities) {
  auto tokens = ParseTokens(
      absl::StrCat("# comment\n\n  ", kAliceToken, "  alice  \n", kBobToken, "\tbob\n"));
  ASSERT_TRUE(tokens.ok()) << tokens.status();
  EXPECT_EQ(tokens->size(), 2u);
  EXPECT_EQ(tokens->at(kAliceToken), "alice");
  EXPECT_EQ(tokens->at(kBobToken), "bob");
}

TEST(ParseTokensTest, RejectsBadFilesWithoutQuotingTokens) {
  const std::string short_token = "abc123";
  for (const std::string& contents :
       {std::string(""), std::string("# only a comment\n"), absl::StrCat(short_token, " eve\n"),
        absl::StrCat(kAliceToken, "\n"), absl::StrCat(kAliceToken, " alice extra\n"),
        absl::StrCat(kAliceToken, " alice\n", kAliceToken, " mallory\n")}) {
    auto tokens = ParseTokens(contents);
    ASSERT_FALSE(tokens.ok()) << contents;
    EXPECT_EQ(tokens.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(tokens.status().message(), Not(HasSubstr(kAliceToken)));
    EXPECT_THAT(tokens.status().message(), Not(HasSubstr(short_token)));
  }
}

// ---------------------------------------------------------------------------------------------
// TLS and mutual TLS

TEST_F(SecurityTest, TlsWithoutAuthenticationIsAnonymous) {
  auto server = StartServer(TlsConfig(pki));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_FALSE((*server)->authenticator->authentication_enabled());
  EXPECT_EQ(WhoAmI((*server)->target(), TrustingClient(pki)).value_or("<error>"), "anonymous");
  // The server name also matches "localhost" (SAN), and a wrong expected name is refused.
  ClientSecurityOptions by_name = TrustingClient(pki);
  by_name.tls_server_name = "localhost";
  EXPECT_TRUE(WhoAmI((*server)->target(), by_name).ok());
  by_name.tls_server_name = "haustra.example.org";
  EXPECT_EQ(WhoAmI((*server)->target(), by_name).status().code(), absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, TlsPlainTextClientCannotTalkToTlsServer) {
  auto server = StartServer(TlsConfig(pki));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ(WhoAmI((*server)->target(), ClientSecurityOptions()).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, TlsClientRefusesServerFromAnotherCa) {
  SecurityConfig config;
  config.tls_cert_file = pki("other-server.crt");
  config.tls_key_file = pki("other-server.key");
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ(WhoAmI((*server)->target(), TrustingClient(pki)).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, TlsServerDoesNotStartWithAKeyThatIsNotTheCertificates) {
  SecurityConfig config = TlsConfig(pki);
  config.tls_key_file = pki("client.key");
  EXPECT_FALSE(StartServer(config).ok());
}

TEST_F(SecurityTest, MtlsIdentityIsTheCertificateSubject) {
  auto server = StartServer(MtlsConfig(pki));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_TRUE((*server)->authenticator->authentication_enabled());
  auto identity = WhoAmI((*server)->target(), AliceClient(pki));
  ASSERT_TRUE(identity.ok()) << identity.status();
  EXPECT_EQ(*identity, "CN=alice,O=Haustra Test");
}

TEST_F(SecurityTest, MtlsClientWithoutCertificateIsRefused) {
  auto server = StartServer(MtlsConfig(pki));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ(WhoAmI((*server)->target(), TrustingClient(pki)).status().code(),
            absl::StatusCode::kUnavailable);
}

TEST_F(SecurityTest, MtlsCertificateFromAnotherCaIsRefusedEvenWithTheSameSubject) {
  auto server = StartServer(MtlsConfig(pki));
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ(WhoAmI((*server)->target(), ImpostorClient(pki)).status().code(),
            absl::StatusCode::kUnavailable);
}

// ---------------------------------------------------------------------------------------------
// Bearer tokens

TEST_F(SecurityTest, TokenMissingWrongAndRightTokensOverTls) {
  SecurityConfig config = TlsConfig(pki);
  config.tokens_file = TokensFile(pki, "tls-tokens", TwoTokens());
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  const std::string target = (*server)->target();

  auto missing = WhoAmI(target, TrustingClient(pki));
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(missing.status().message(), HasSubstr("Bearer"));

  ClientSecurityOptions wrong = TrustingClient(pki);
  wrong.token = "not-a-known-token-0123456789";
  auto refused = WhoAmI(target, wrong);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(refused.status().message(), Not(HasSubstr(wrong.token)));

  ClientSecurityOptions prefix = TrustingClient(pki);  // a prefix of a real token is not the token
  prefix.token = std::string(kAliceToken).substr(0, 20);
  EXPECT_EQ(WhoAmI(target, prefix).status().code(), absl::StatusCode::kUnauthenticated);

  ClientSecurityOptions alice = TrustingClient(pki);
  alice.token = kAliceToken;
  EXPECT_EQ(WhoAmI(target, alice).value_or("<error>"), "alice");
  ClientSecurityOptions bob = TrustingClient(pki);
  bob.token = kBobToken;
  EXPECT_EQ(WhoAmI(target, bob).value_or("<error>"), "bob");
}

TEST_F(SecurityTest, TokenAuthorizationHeaderMustBeBearer) {
  SecurityConfig config = TlsConfig(pki);
  config.tokens_file = TokensFile(pki, "scheme-tokens", TwoTokens());
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ(WhoAmI((*server)->target(), TrustingClient(pki), absl::StrCat("Basic ", kAliceToken))
                .status()
                .code(),
            absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(WhoAmI((*server)->target(), TrustingClient(pki), absl::StrCat("bearer ", kAliceToken))
                .value_or("<error>"),
            "alice");
}

TEST_F(SecurityTest, TokenTokenFromAFileWithTheAtSign) {
  SecurityConfig config = TlsConfig(pki);
  config.tokens_file = TokensFile(pki, "at-tokens", TwoTokens());
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  ClientSecurityOptions options = TrustingClient(pki);
  options.token = absl::StrCat("@", TokensFile(pki, "bob.token", absl::StrCat(kBobToken, "\n")));
  EXPECT_EQ(WhoAmI((*server)->target(), options).value_or("<error>"), "bob");
}

TEST_F(SecurityTest, TokenPlainTextLoopbackCarriesTheTokenButRemoteIsRefused) {
  SecurityConfig config;
  config.tokens_file = TokensFile(pki, "plain-tokens", TwoTokens());
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  ClientSecurityOptions alice;
  alice.token = kAliceToken;
  EXPECT_EQ(WhoAmI((*server)->target(), alice).value_or("<error>"), "alice");
  EXPECT_EQ(WhoAmI((*server)->target(), ClientSecurityOptions()).status().code(),
            absl::StatusCode::kUnauthenticated);

  auto remote = client::CreateChannel("10.1.2.3:50051", alice);
  EXPECT_EQ(remote.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(remote.status().message(), Not(HasSubstr(kAliceToken)));
  alice.use_tls = true;
  EXPECT_TRUE(client::CreateChannel("10.1.2.3:50051", alice).ok());
}

TEST_F(SecurityTest, TokenReloadPicksUpChangesAndKeepsOldTokensOnError) {
  SecurityConfig config = TlsConfig(pki);
  config.tokens_file = TokensFile(pki, "reload-tokens", TwoTokens());
  auto server = StartServer(config);
  ASSERT_TRUE(server.ok()) << server.status();
  const std::string target = (*server)->target();
  ClientSecurityOptions alice = TrustingClient(pki), carol = TrustingClient(pki);
  alice.token = kAliceToken;
  carol.token = kCarolToken;
  ASSERT_EQ(WhoAmI(target, alice).value_or("<error>"), "alice");
  EXPECT_EQ(WhoAmI(target, carol).status().code(), absl::StatusCode::kUnauthenticated);

  // alice revoked, carol added.
  WriteFile(config.tokens_file, absl::StrCat(kCarolToken, " carol\n", kBobToken, " bob\n"));
  ASSERT_TRUE((*server)->authenticator->ReloadTokens().ok());
  EXPECT_EQ((*server)->authenticator->token_count(), 2u);
  EXPECT_EQ(WhoAmI(target, carol).value_or("<error>"), "carol");
  EXPECT_EQ(WhoAmI(target, alice).status().code(), absl::StatusCode::kUnauthenticated);

  // A broken file (or a vanished one) leaves carol and bob in force.
  WriteFile(config.tokens_file, absl::StrCat(kAliceToken, " alice extra-field\n"));
  const absl::Status bad = (*server)->authenticator->ReloadTokens();
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.message(), HasSubstr("previous tokens stay in force"));
  fs::remove(config.tokens_file);
  EXPECT_FALSE((*server)->authenticator->ReloadTokens().ok());
  EXPECT_EQ(WhoAmI(target, carol).value_or("<error>"), "carol");
  EXPECT_EQ(WhoAmI(target, alice).status().code(), absl::StatusCode::kUnauthenticated);
}

TEST_F(SecurityTest, TokenCreateFailsOnABadTokensFile) {
  SecurityConfig config = TlsConfig(pki);
  config.tokens_file = TokensFile(pki, "bad-tokens", "tooshort alice\n");
  EXPECT_EQ(Authenticator::Create(config).status().code(), absl::StatusCode::kInvalidArgument);
}

// Runs in a fresh process (threadsafe death-test style re-executes the binary) so that no
// gRPC thread exists that has SIGHUP unblocked, as TokenReloader's contract requires.
TEST(TokenReloaderDeathTest, SighupReloadsTheTokens) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        std::string dir = (fs::temp_directory_path() / "haustra-sighup-XXXXXX").string();
        if (mkdtemp(dir.data()) == nullptr) std::_Exit(2);
        const std::string path = dir + "/tokens";
        WriteFile(path, absl::StrCat(kAliceToken, " alice\n"));
        SecurityConfig config;
        config.tokens_file = path;
        auto authenticator = Authenticator::Create(config);
        int code = 0;
        if (!authenticator.ok() || (*authenticator)->token_count() != 1) code = 3;
        std::promise<size_t> reloaded;
        auto reloader = TokenReloader::Start(authenticator->get(),
                                             [&reloaded](const absl::Status& status, size_t count) {
                                               reloaded.set_value(status.ok() ? count : 0);
                                             });
        if (code == 0 && !reloader.ok()) code = 4;
        if (code == 0) {
          WriteFile(path, TwoTokens());
          kill(getpid(), SIGHUP);  // blocked in this thread: only the reloader's sigwait takes it
          auto future = reloaded.get_future();
          if (future.wait_for(std::chrono::seconds(10)) != std::future_status::ready) {
            code = 5;
          } else if (future.get() != 2) {
            code = 6;
          }
          reloader->reset();  // stops and joins the waiting thread
        }
        fs::remove_all(dir);
        std::_Exit(code);
      },
      ::testing::ExitedWithCode(0), "");
}

// ---------------------------------------------------------------------------------------------
// Both a client CA and tokens: either suffices

class EitherCredentialTest : public SecurityTest {
 protected:
  void SetUp() override {
    SecurityConfig config = MtlsConfig(pki);
    config.tokens_file = TokensFile(pki, "either-tokens", TwoTokens());
    auto server = StartServer(config);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
  }
  std::unique_ptr<TestServer> server_;
};

TEST_F(EitherCredentialTest, CertificateAloneGivesTheSubject) {
  EXPECT_EQ(WhoAmI(server_->target(), AliceClient(pki)).value_or("<error>"),
            "CN=alice,O=Haustra Test");
}

TEST_F(EitherCredentialTest, TokenAloneGivesTheTokensIdentity) {
  ClientSecurityOptions bob = TrustingClient(pki);
  bob.token = kBobToken;
  EXPECT_EQ(WhoAmI(server_->target(), bob).value_or("<error>"), "bob");
}

TEST_F(EitherCredentialTest, TokenDecidesWhenBothArePresent) {
  ClientSecurityOptions both = AliceClient(pki);
  both.token = kBobToken;
  EXPECT_EQ(WhoAmI(server_->target(), both).value_or("<error>"), "bob");
  both.token = "not-a-known-token-0123456789";  // a bad token is not rescued by the certificate
  EXPECT_EQ(WhoAmI(server_->target(), both).status().code(), absl::StatusCode::kUnauthenticated);
}

TEST_F(EitherCredentialTest, NeitherIsUnauthenticatedAndForeignCertificatesAreRefused) {
  auto neither = WhoAmI(server_->target(), TrustingClient(pki));
  EXPECT_EQ(neither.status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(neither.status().message(), HasSubstr("client certificate"));
  ClientSecurityOptions impostor = ImpostorClient(pki);
  impostor.token = kBobToken;  // even a good token does not get a foreign certificate through
  EXPECT_EQ(WhoAmI(server_->target(), impostor).status().code(), absl::StatusCode::kUnavailable);
}

// ---------------------------------------------------------------------------------------------
// Client options

TEST(ClientSecurityOptionsTest, EnvironmentFillsOnlyWhatFlagsLeftEmpty) {
  const std::map<std::string, std::string> env = {
      {"HAUSTRA_TLS_CA", "/env/ca.crt"},  {"HAUSTRA_TLS_CERT", "/env/c.crt"},
      {"HAUSTRA_TLS_KEY", "/env/c.key"},  {"HAUSTRA_TOKEN", "env-token"},
      {"HAUSTRA_TLS_SERVER_NAME", "svc"}, {"HAUSTRA_TLS", "1"}};
  auto lookup = [&env](const std::string& name) -> std::optional<std::string> {
    auto it = env.find(name);
    if (it == env.end()) return std::nullopt;
    return it->second;
  };
  ClientSecurityOptions flags;
  flags.tls_ca = "/flag/ca.crt";
  flags.token = "flag-token";
  const ClientSecurityOptions merged = client::WithEnvironmentFallbacks(flags, lookup);
  EXPECT_EQ(merged.tls_ca, "/flag/ca.crt");
  EXPECT_EQ(merged.token, "flag-token");
  EXPECT_EQ(merged.tls_cert, "/env/c.crt");
  EXPECT_EQ(merged.tls_key, "/env/c.key");
  EXPECT_EQ(merged.tls_server_name, "svc");
  EXPECT_TRUE(merged.use_tls);

  const ClientSecurityOptions none = client::WithEnvironmentFallbacks(
      ClientSecurityOptions(), [](const std::string&) { return std::nullopt; });
  EXPECT_FALSE(none.tls_enabled());
  EXPECT_TRUE(none.token.empty());

  // A server name in the environment of a plain-text client is ignored, not an error.
  const ClientSecurityOptions plain = client::WithEnvironmentFallbacks(
      ClientSecurityOptions(), [](const std::string& name) -> std::optional<std::string> {
        if (name == "HAUSTRA_TLS_SERVER_NAME") return "localhost";
        return std::nullopt;
      });
  EXPECT_FALSE(plain.tls_enabled());
  EXPECT_TRUE(plain.tls_server_name.empty());
  EXPECT_TRUE(plain.Validate().ok());
}

TEST_F(SecurityTest, ClientValidateRejectsHalfPairsAndMissingFiles) {
  EXPECT_TRUE(ClientSecurityOptions().Validate().ok());
  EXPECT_TRUE(AliceClient(pki).Validate().ok());
  ClientSecurityOptions half = AliceClient(pki);
  half.tls_key.clear();
  EXPECT_EQ(half.Validate().code(), absl::StatusCode::kInvalidArgument);
  ClientSecurityOptions missing = TrustingClient(pki);
  missing.tls_ca = pki("no-such-ca.crt");
  EXPECT_THAT(missing.Validate().message(), HasSubstr("no-such-ca.crt"));
  ClientSecurityOptions name_without_tls;
  name_without_tls.tls_server_name = "svc";
  EXPECT_FALSE(name_without_tls.Validate().ok());
  ClientSecurityOptions spaced = TrustingClient(pki);
  spaced.token = "has a space";
  EXPECT_FALSE(client::MakeChannelCredentials(spaced, "127.0.0.1:1").ok());
}

}  // namespace
}  // namespace haustra::server
