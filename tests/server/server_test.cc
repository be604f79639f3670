// The Reconstruction service end to end, with a deterministic fake pipeline, over both an
// in-process channel and a loopback port (127.0.0.1:0): every RPC, every error status, identity
// isolation, concurrency, resume after a dropped stream, idle expiry, graceful drain.
#include <condition_variable>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <google/protobuf/util/message_differencer.h>
#include <gmock/gmock.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "haustra/v1/haustra.grpc.pb.h"
#include "proto/convert/convert.h"
#include "server/image_header.h"
#include "server/server.h"
#include "server/session.h"
#include "server/session_registry.h"
#include "tests/server/fake_reconstructor.h"

namespace haustra::server {
namespace {

using ::testing::HasSubstr;

constexpr int kSize = 32;

// ---- helpers --------------------------------------------------------------------------------

std::string Png(const cv::Mat& image) {
  std::vector<uchar> bytes;
  cv::imencode(".png", image, bytes);
  return std::string(bytes.begin(), bytes.end());
}

// Frame `index` of sequence `seq`: a gray pattern unique to both.
cv::Mat FrameImage(int seq, int index, int size = kSize) {
  cv::Mat image(size, size, CV_8UC1);
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      image.at<uchar>(y, x) = static_cast<uchar>((x * (seq + 3) + y * (index + 1) + 7 * seq) % 200);
    }
  }
  return image;
}

v1::Frame MakeFrame(int seq, int index) {
  v1::Frame frame;
  frame.set_image(Png(FrameImage(seq, index)));
  frame.set_index(index);
  frame.set_timestamp_s(index * 0.2);
  return frame;
}

v1::SessionConfig TestConfig(uint64_t seed = 1, const std::string& label = "patient-123") {
  v1::SessionConfig config;
  v1::Camera* camera = config.mutable_camera();
  camera->set_model(v1::Camera::MODEL_PINHOLE);
  camera->set_width_px(kSize);
  camera->set_height_px(kSize);
  camera->set_fx_px(20);
  camera->set_fy_px(20);
  camera->set_cx_px(15.5);
  camera->set_cy_px(15.5);
  config.set_pipeline("fake");
  config.mutable_options()->set_seed(seed);
  config.set_label(label);
  return config;
}

v1::StreamRequest OpenRequest(const v1::SessionConfig& config) {
  v1::StreamRequest request;
  *request.mutable_open()->mutable_config() = config;
  return request;
}

v1::StreamRequest ResumeRequest() {
  v1::StreamRequest request;
  request.mutable_resume();
  return request;
}

v1::StreamRequest FrameRequest(v1::Frame frame) {
  v1::StreamRequest request;
  *request.mutable_frame() = std::move(frame);
  return request;
}

void SetCaller(grpc::ClientContext* context, const std::string& identity,
               const std::string& session_id = "") {
  context->AddMetadata("x-test-identity", identity);
  if (!session_id.empty()) context->AddMetadata(kSessionIdMetadataKey, session_id);
}

// The updates a fake pipeline gives for frames 0..n-1 of `seq`, computed locally.
std::vector<v1::FrameUpdate> Expected(int seq, int n, uint64_t seed = 1,
                                      ReconstructionModel* model = nullptr) {
  Camera camera = *convert::FromProto(TestConfig().camera());
  testing::FakeReconstructor fake(camera, LightCalibration{}, seed);
  std::vector<v1::FrameUpdate> out;
  for (int i = 0; i < n; ++i) {
    FrameInput input{FrameImage(seq, i), i, i * 0.2};
    out.push_back(convert::ToProto(*fake.ProcessFrame(input)));
  }
  if (model) *model = fake.Model();
  return out;
}

bool SameUpdates(const std::vector<v1::FrameUpdate>& a, const std::vector<v1::FrameUpdate>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!google::protobuf::util::MessageDifferencer::Equals(a[i], b[i])) return false;
  }
  return true;
}

struct StreamOutcome {
  grpc::Status status;
  std::optional<v1::SessionOpened> opened;
  std::vector<v1::FrameUpdate> updates;
  std::string metadata_session_id;
};

// Sends `first` then every request of `rest` from a writer thread, half-closes, and reads
// every response until the server finishes.
StreamOutcome RunStream(v1::Reconstruction::Stub* stub, grpc::ClientContext* context,
                        const v1::StreamRequest& first, const std::vector<v1::StreamRequest>& rest) {
  StreamOutcome outcome;
  auto stream = stub->Stream(context);
  std::thread writer([&] {
    if (stream->Write(first)) {
      for (const v1::StreamRequest& request : rest) {
        if (!stream->Write(request)) break;
      }
    }
    stream->WritesDone();
  });
  v1::StreamResponse response;
  while (stream->Read(&response)) {
    if (response.has_opened()) {
      outcome.opened = response.opened();
    } else {
      outcome.updates.push_back(response.update());
    }
  }
  writer.join();
  outcome.status = stream->Finish();
  auto it = context->GetServerInitialMetadata().find(kSessionIdMetadataKey);
  if (it != context->GetServerInitialMetadata().end()) {
    outcome.metadata_session_id = std::string(it->second.data(), it->second.size());
  }
  return outcome;
}

std::vector<v1::StreamRequest> Frames(int seq, int from, int to) {
  std::vector<v1::StreamRequest> out;
  for (int i = from; i < to; ++i) out.push_back(FrameRequest(MakeFrame(seq, i)));
  return out;
}

class FakeClock {
 public:
  absl::Time Now() {
    std::lock_guard<std::mutex> lock(mu_);
    return now_;
  }
  void Advance(absl::Duration d) {
    std::lock_guard<std::mutex> lock(mu_);
    now_ += d;
  }

 private:
  std::mutex mu_;
  absl::Time now_ = absl::FromUnixSeconds(1'700'000'000);
};

// Signals when a session's stream has detached (the server's on_stream_done hook).
class StreamDoneWaiter {
 public:
  void Notify(const std::string& id) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++done_[id];
    }
    cv_.notify_all();
  }
  // Waits for the count-th detach of `id` (a safety timeout only; never expected to matter).
  bool WaitFor(const std::string& id, int count) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::seconds(30), [&] { return done_[id] >= count; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::string, int> done_;
};

enum class Transport { kInProcess, kLoopback };

class ServerTest : public ::testing::TestWithParam<Transport> {
 protected:
  void StartServer(ServerConfig config = ServerConfig()) {
    config.listen_address = "127.0.0.1:0";
    config.worker_threads = 2;
    ServiceDeps deps;
    deps.factory = testing::MakeFakeReconstructor;
    deps.pipelines = {"fake", "fake2"};
    deps.default_pipeline = "fake";
    deps.identify = [](const grpc::ServerContextBase& context) -> absl::StatusOr<std::string> {
      auto it = context.client_metadata().find("x-test-identity");
      if (it == context.client_metadata().end()) return std::string("anonymous");
      std::string identity(it->second.data(), it->second.size());
      if (identity == "nobody") return absl::UnauthenticatedError("no credentials");
      return identity;
    };
    // HAUSTRA_TEST_LOG=1 shows the server's log lines.
    deps.logger = std::getenv("HAUSTRA_TEST_LOG") != nullptr
                      ? std::make_shared<spdlog::logger>(
                            "test", std::make_shared<spdlog::sinks::stderr_color_sink_mt>())
                      : std::make_shared<spdlog::logger>(
                            "test", std::make_shared<spdlog::sinks::null_sink_mt>());
    deps.clock = [this] { return clock_.Now(); };
    deps.on_stream_done = [this](const std::string& id) { done_.Notify(id); };
    deps.version = "test";
    absl::StatusOr<std::unique_ptr<HaustraServer>> server =
        HaustraServer::Start(config, grpc::InsecureServerCredentials(), std::move(deps));
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    if (GetParam() == Transport::kInProcess) {
      channel_ = server_->InProcessChannel();
    } else {
      grpc::ChannelArguments args;
      args.SetMaxSendMessageSize(64 << 20);
      channel_ = grpc::CreateCustomChannel(absl::StrCat("127.0.0.1:", server_->port()),
                                           grpc::InsecureChannelCredentials(), args);
    }
    stub_ = v1::Reconstruction::NewStub(channel_);
  }

  void TearDown() override {
    stub_.reset();
    channel_.reset();
    if (server_) server_->Shutdown(absl::Seconds(5));
  }

  StreamOutcome Open(const std::string& identity, const v1::SessionConfig& config,
                     const std::vector<v1::StreamRequest>& frames,
                     const std::string& session_id = "") {
    grpc::ClientContext context;
    SetCaller(&context, identity, session_id);
    return RunStream(stub_.get(), &context, OpenRequest(config), frames);
  }

  grpc::Status Get(const std::string& identity, const std::string& id, v1::SessionInfo* info) {
    grpc::ClientContext context;
    SetCaller(&context, identity, id);
    return stub_->GetSession(&context, v1::GetSessionRequest(), info);
  }

  grpc::Status Model(const std::string& identity, const std::string& id,
                     std::vector<v1::ModelChunk>* chunks) {
    grpc::ClientContext context;
    SetCaller(&context, identity, id);
    auto reader = stub_->GetModel(&context, v1::GetModelRequest());
    v1::ModelChunk chunk;
    while (reader->Read(&chunk)) chunks->push_back(chunk);
    return reader->Finish();
  }

  FakeClock clock_;
  StreamDoneWaiter done_;
  std::unique_ptr<HaustraServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Reconstruction::Stub> stub_;
};

INSTANTIATE_TEST_SUITE_P(Transports, ServerTest,
                         ::testing::Values(Transport::kInProcess, Transport::kLoopback),
                         [](const auto& info) {
                           return info.param == Transport::kInProcess ? "InProcess" : "Loopback";
                         });

// ---- RPCs -----------------------------------------------------------------------------------

TEST_P(ServerTest, ServerInfoReportsPipelinesLimitsAndIdentity) {
  ServerConfig config;
  config.limits.max_sessions = 7;
  StartServer(config);
  grpc::ClientContext context;
  SetCaller(&context, "alice");
  v1::ServerInfo info;
  ASSERT_TRUE(stub_->GetServerInfo(&context, v1::GetServerInfoRequest(), &info).ok());
  EXPECT_EQ(info.version(), "test");
  EXPECT_THAT(info.pipelines(), ::testing::ElementsAre("fake", "fake2"));
  EXPECT_EQ(info.default_pipeline(), "fake");
  EXPECT_EQ(info.limits().max_sessions(), 7);
  EXPECT_EQ(info.limits().max_message_bytes(), config.limits.max_message_bytes);
  EXPECT_EQ(info.identity(), "alice");
  EXPECT_EQ(info.session_count(), 0);
}

TEST_P(ServerTest, StreamReturnsOneUpdatePerFrameInOrderEqualToThePipeline) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(), Frames(0, 0, 12));
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_TRUE(out.opened.has_value());
  EXPECT_EQ(out.opened->session_id().size(), 32u);  // 128 random bits in hex
  EXPECT_EQ(out.opened->session_id(), out.metadata_session_id);
  EXPECT_EQ(out.opened->next_frame_index(), 0);
  EXPECT_FALSE(out.opened->resumed());
  EXPECT_TRUE(SameUpdates(out.updates, Expected(0, 12)));
}

TEST_P(ServerTest, ServerMadeIdsDiffer) {
  StartServer();
  StreamOutcome a = Open("anonymous", TestConfig(), {});
  StreamOutcome b = Open("anonymous", TestConfig(), {});
  ASSERT_TRUE(a.opened && b.opened);
  EXPECT_NE(a.opened->session_id(), b.opened->session_id());
}

TEST_P(ServerTest, ClientChosenIdIsUsed) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(), Frames(0, 0, 2),
                           "0b5c3c6e-8f7a-4d0e-9a51-3f1f6b2c9d10");
  ASSERT_TRUE(out.status.ok());
  EXPECT_EQ(out.opened->session_id(), "0b5c3c6e-8f7a-4d0e-9a51-3f1f6b2c9d10");
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "0b5c3c6e-8f7a-4d0e-9a51-3f1f6b2c9d10", &info).ok());
  EXPECT_EQ(info.next_frame_index(), 2);
  EXPECT_EQ(info.frames_processed(), 2);
  EXPECT_EQ(info.config().label(), "patient-123");
}

TEST_P(ServerTest, CreateGetListCloseSessions) {
  StartServer();
  v1::CreateSessionRequest create;
  *create.mutable_config() = TestConfig();
  v1::SessionInfo created;
  {
    grpc::ClientContext context;
    SetCaller(&context, "alice", "alice-1");
    ASSERT_TRUE(stub_->CreateSession(&context, create, &created).ok());
  }
  EXPECT_EQ(created.session_id(), "alice-1");
  EXPECT_EQ(created.owner(), "alice");
  EXPECT_EQ(created.state(), v1::SessionInfo::STATE_IDLE);
  {
    grpc::ClientContext context;
    SetCaller(&context, "alice");  // no id: the server makes one
    v1::SessionInfo other;
    ASSERT_TRUE(stub_->CreateSession(&context, create, &other).ok());
    EXPECT_EQ(other.session_id().size(), 32u);
  }
  // Frames come through Stream `resume`.
  {
    grpc::ClientContext context;
    SetCaller(&context, "alice", "alice-1");
    StreamOutcome out = RunStream(stub_.get(), &context, ResumeRequest(), Frames(0, 0, 3));
    ASSERT_TRUE(out.status.ok()) << out.status.error_message();
    EXPECT_TRUE(out.opened->resumed());
    EXPECT_TRUE(SameUpdates(out.updates, Expected(0, 3)));
  }
  v1::SessionInfo info;
  ASSERT_TRUE(Get("alice", "alice-1", &info).ok());
  EXPECT_EQ(info.frames_accepted(), 3);
  v1::ListSessionsResponse list;
  {
    grpc::ClientContext context;
    SetCaller(&context, "alice");
    ASSERT_TRUE(stub_->ListSessions(&context, v1::ListSessionsRequest(), &list).ok());
  }
  EXPECT_EQ(list.sessions_size(), 2);
  v1::CloseSessionResponse closed;
  {
    grpc::ClientContext context;
    SetCaller(&context, "alice", "alice-1");
    ASSERT_TRUE(stub_->CloseSession(&context, v1::CloseSessionRequest(), &closed).ok());
  }
  EXPECT_EQ(closed.session().state(), v1::SessionInfo::STATE_CLOSED);
  EXPECT_EQ(Get("alice", "alice-1", &info).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(server_->session_count(), 1);
}

TEST_P(ServerTest, ModelComesInChunksAndEqualsThePipelineModel) {
  ServerConfig config;
  config.limits.model_chunk_bytes = 4096;
  StartServer(config);
  StreamOutcome out = Open("anonymous", TestConfig(), Frames(0, 0, 10), "model-1");
  ASSERT_TRUE(out.status.ok());
  std::vector<v1::ModelChunk> chunks;
  ASSERT_TRUE(Model("anonymous", "model-1", &chunks).ok());
  EXPECT_GT(chunks.size(), 2u);
  for (const v1::ModelChunk& chunk : chunks) {
    EXPECT_LE(static_cast<int64_t>(chunk.ByteSizeLong()), config.limits.model_chunk_bytes);
  }
  absl::StatusOr<ReconstructionModel> model = convert::FromChunks(chunks);
  ASSERT_TRUE(model.ok()) << model.status();
  ReconstructionModel expected;
  Expected(0, 10, 1, &expected);
  ASSERT_EQ(model->folds.size(), expected.folds.size());
  ASSERT_EQ(model->trajectory.size(), expected.trajectory.size());
  for (size_t i = 0; i < expected.folds.size(); ++i) {
    EXPECT_EQ(model->folds[i].points_world_mm, expected.folds[i].points_world_mm);
    EXPECT_EQ(model->folds[i].circumference_mm, expected.folds[i].circumference_mm);
  }
  for (size_t i = 0; i < expected.trajectory.size(); ++i) {
    EXPECT_TRUE(model->trajectory[i].world_from_frame.isApprox(
        expected.trajectory[i].world_from_frame, 0.0));
  }
  EXPECT_EQ(chunks[0].header().next_frame_index(), 10);
  EXPECT_GT(model->travel_distance_mm, 0.0);
  EXPECT_EQ(model->travel_distance_mm, expected.travel_distance_mm);
  EXPECT_EQ(model->distance_from_start_mm, expected.distance_from_start_mm);
}

TEST_P(ServerTest, HealthReportsServing) {
  StartServer();
  auto health = grpc::health::v1::Health::NewStub(channel_);
  for (const std::string service : {"", kServiceName}) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(health->Check(&context, request, &response).ok());
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  }
}

// ---- errors ---------------------------------------------------------------------------------

TEST_P(ServerTest, FirstRequestMustOpenOrResume) {
  StartServer();
  grpc::ClientContext context;
  StreamOutcome out = RunStream(stub_.get(), &context, FrameRequest(MakeFrame(0, 0)), {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("first request"));
  EXPECT_FALSE(out.opened.has_value());
}

TEST_P(ServerTest, EmptyStreamIsInvalid) {
  StartServer();
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  stream->WritesDone();
  v1::StreamResponse response;
  EXPECT_FALSE(stream->Read(&response));
  grpc::Status status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(status.error_message(), HasSubstr("open"));
}

TEST_P(ServerTest, SecondOpenOnAStreamIsInvalid) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(), {OpenRequest(TestConfig())});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(out.opened.has_value());
}

TEST_P(ServerTest, InvalidConfigurationsAreRejected) {
  StartServer();
  v1::SessionConfig no_camera = TestConfig();
  no_camera.clear_camera();
  StreamOutcome out = Open("anonymous", no_camera, {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("camera"));

  v1::SessionConfig bad_pipeline = TestConfig();
  bad_pipeline.set_pipeline("nope");
  out = Open("anonymous", bad_pipeline, {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("fake, fake2"));

  v1::SessionConfig bad_option = TestConfig();
  bad_option.mutable_options()->set_min_common_label_fraction(2.0);
  out = Open("anonymous", bad_option, {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  out = Open("anonymous", TestConfig(), {}, "bad id with spaces");
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(server_->session_count(), 0);
}

TEST_P(ServerTest, MissingSessionIdIsInvalid) {
  StartServer();
  v1::SessionInfo info;
  grpc::ClientContext context;
  grpc::Status status = stub_->GetSession(&context, v1::GetSessionRequest(), &info);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(status.error_message(), HasSubstr("haustra-session-id"));
}

TEST_P(ServerTest, UnknownSessionIsNotFound) {
  StartServer();
  grpc::ClientContext context;
  SetCaller(&context, "anonymous", "no-such-session");
  StreamOutcome out = RunStream(stub_.get(), &context, ResumeRequest(), {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::NOT_FOUND);
  v1::SessionInfo info;
  EXPECT_EQ(Get("anonymous", "no-such-session", &info).error_code(), grpc::StatusCode::NOT_FOUND);
  std::vector<v1::ModelChunk> chunks;
  EXPECT_EQ(Model("anonymous", "no-such-session", &chunks).error_code(),
            grpc::StatusCode::NOT_FOUND);
}

TEST_P(ServerTest, DuplicateIdAlreadyExists) {
  StartServer();
  ASSERT_TRUE(Open("anonymous", TestConfig(), {}, "dup").status.ok());
  StreamOutcome out = Open("anonymous", TestConfig(), {}, "dup");
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
}

TEST_P(ServerTest, SecondLiveStreamIsFailedPrecondition) {
  StartServer();
  grpc::ClientContext first;
  SetCaller(&first, "anonymous", "busy");
  auto stream = stub_->Stream(&first);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));  // opened: the stream is attached now
  ASSERT_TRUE(response.has_opened());

  grpc::ClientContext second;
  SetCaller(&second, "anonymous", "busy");
  StreamOutcome out = RunStream(stub_.get(), &second, ResumeRequest(), {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_THAT(out.status.error_message(), HasSubstr("live stream"));

  // The first stream is untouched.
  ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, 0))));
  ASSERT_TRUE(stream->Read(&response));
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(response.update(),
                                                                 Expected(0, 1)[0]));
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_P(ServerTest, ImageOverTheLimitsIsResourceExhaustedBeforeDecoding) {
  ServerConfig config;
  config.limits.max_image_width_px = 64;
  config.limits.max_image_height_px = 64;
  StartServer(config);
  v1::Frame big;
  big.set_image(Png(cv::Mat(80, 80, CV_8UC1, cv::Scalar(50))));
  StreamOutcome out = Open("anonymous", TestConfig(), {FrameRequest(MakeFrame(0, 0)),
                                                       FrameRequest(big)});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(out.status.error_message(), HasSubstr("80 x 80"));
  EXPECT_THAT(out.status.error_message(), HasSubstr("64 x 64"));
}

TEST_P(ServerTest, MessageOverTheLimitIsResourceExhaustedAndOthersContinue) {
  ServerConfig config;
  config.limits.max_message_bytes = 64 << 10;
  config.limits.model_chunk_bytes = 32 << 10;
  StartServer(config);
  v1::Frame huge = MakeFrame(0, 0);
  huge.set_image(std::string(100 << 10, 'x'));
  StreamOutcome out = Open("anonymous", TestConfig(), {FrameRequest(huge)});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  StreamOutcome fine = Open("anonymous", TestConfig(), Frames(1, 0, 3));
  EXPECT_TRUE(fine.status.ok());
  EXPECT_TRUE(SameUpdates(fine.updates, Expected(1, 3)));
}

TEST_P(ServerTest, BadFramesGetErrorUpdatesAndTheSessionContinues) {
  StartServer();
  v1::Frame garbage;
  garbage.set_image("definitely not an image");
  garbage.set_index(1);
  v1::Frame white;
  white.set_image(Png(cv::Mat(kSize, kSize, CV_8UC1, cv::Scalar(255))));
  white.set_index(2);
  v1::Frame wrong_size;
  wrong_size.set_image(Png(cv::Mat(16, 16, CV_8UC1, cv::Scalar(9))));
  wrong_size.set_index(3);
  std::vector<v1::StreamRequest> frames = {FrameRequest(MakeFrame(0, 0)), FrameRequest(garbage),
                                           FrameRequest(white), FrameRequest(wrong_size)};
  for (int i = 4; i < 6; ++i) frames.push_back(FrameRequest(MakeFrame(0, i)));
  StreamOutcome out = Open("anonymous", TestConfig(), frames, "bad-frames");
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.updates.size(), 6u);
  for (int i = 1; i <= 3; ++i) {
    EXPECT_EQ(out.updates[i].index(), i);
    EXPECT_EQ(out.updates[i].status(), v1::FRAME_STATUS_ERROR);
    EXPECT_EQ(out.updates[i].error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  }
  EXPECT_THAT(out.updates[1].error().message(), HasSubstr("neither PNG nor JPEG"));
  EXPECT_THAT(out.updates[2].error().message(), HasSubstr("rejects white"));
  EXPECT_THAT(out.updates[3].error().message(), HasSubstr("16 x 16"));
  EXPECT_EQ(out.updates[4].status(), v1::FRAME_STATUS_OK);
  EXPECT_EQ(out.updates[5].status(), v1::FRAME_STATUS_OK);
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "bad-frames", &info).ok());
  EXPECT_EQ(info.frames_processed(), 6);
  EXPECT_EQ(info.frames_failed(), 3);
}

TEST_P(ServerTest, DecreasingFrameIndexIsInvalid) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(),
                           {FrameRequest(MakeFrame(0, 0)), FrameRequest(MakeFrame(0, 5)),
                            FrameRequest(MakeFrame(0, 3))});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("expects an index >= 6"));
}

TEST_P(ServerTest, SessionLimitIsResourceExhausted) {
  ServerConfig config;
  config.limits.max_sessions = 2;
  StartServer(config);
  ASSERT_TRUE(Open("a", TestConfig(), {}).status.ok());
  ASSERT_TRUE(Open("b", TestConfig(), {}).status.ok());
  StreamOutcome out = Open("c", TestConfig(), {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  v1::CreateSessionRequest create;
  *create.mutable_config() = TestConfig();
  grpc::ClientContext context;
  v1::SessionInfo info;
  EXPECT_EQ(stub_->CreateSession(&context, create, &info).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
}

TEST_P(ServerTest, UnauthenticatedCallerIsRefusedEverywhere) {
  StartServer();
  StreamOutcome out = Open("nobody", TestConfig(), {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  grpc::ClientContext context;
  SetCaller(&context, "nobody");
  v1::ListSessionsResponse list;
  EXPECT_EQ(stub_->ListSessions(&context, v1::ListSessionsRequest(), &list).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
}

TEST_P(ServerTest, OneIdentityCannotReachAnothersSession) {
  StartServer();
  ASSERT_TRUE(Open("alice", TestConfig(), Frames(0, 0, 2), "alice-s").status.ok());

  grpc::ClientContext resume;
  SetCaller(&resume, "bob", "alice-s");
  StreamOutcome out = RunStream(stub_.get(), &resume, ResumeRequest(), Frames(0, 2, 4));
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  v1::SessionInfo info;
  EXPECT_EQ(Get("bob", "alice-s", &info).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  std::vector<v1::ModelChunk> chunks;
  EXPECT_EQ(Model("bob", "alice-s", &chunks).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(chunks.empty());
  {
    grpc::ClientContext context;
    SetCaller(&context, "bob", "alice-s");
    v1::CloseSessionResponse closed;
    EXPECT_EQ(stub_->CloseSession(&context, v1::CloseSessionRequest(), &closed).error_code(),
              grpc::StatusCode::PERMISSION_DENIED);
  }
  {
    grpc::ClientContext context;
    SetCaller(&context, "bob", "alice-s");  // taking over the id
    v1::CreateSessionRequest create;
    *create.mutable_config() = TestConfig();
    EXPECT_EQ(stub_->CreateSession(&context, create, &info).error_code(),
              grpc::StatusCode::PERMISSION_DENIED);
  }
  {
    grpc::ClientContext context;
    SetCaller(&context, "bob");
    v1::ListSessionsResponse list;
    ASSERT_TRUE(stub_->ListSessions(&context, v1::ListSessionsRequest(), &list).ok());
    EXPECT_EQ(list.sessions_size(), 0);
  }
  // Alice's session is untouched.
  ASSERT_TRUE(Get("alice", "alice-s", &info).ok());
  EXPECT_EQ(info.frames_processed(), 2);
  EXPECT_EQ(info.state(), v1::SessionInfo::STATE_IDLE);
}

// ---- concurrency, resume, idle, shutdown ----------------------------------------------------

TEST_P(ServerTest, EightConcurrentSessionsGiveTheSameResultsAsEightSequentialOnes) {
  constexpr int kSessions = 8, kFrames = 15;
  StartServer();
  std::vector<std::vector<v1::FrameUpdate>> sequential(kSessions), concurrent(kSessions);
  for (int s = 0; s < kSessions; ++s) {
    StreamOutcome out = Open("anonymous", TestConfig(s + 1), Frames(s, 0, kFrames));
    ASSERT_TRUE(out.status.ok());
    sequential[s] = out.updates;
  }
  std::vector<std::thread> threads;
  std::vector<grpc::Status> statuses(kSessions);
  for (int s = 0; s < kSessions; ++s) {
    threads.emplace_back([&, s] {
      StreamOutcome out = Open("anonymous", TestConfig(s + 1), Frames(s, 0, kFrames));
      statuses[s] = out.status;
      concurrent[s] = out.updates;
    });
  }
  for (std::thread& t : threads) t.join();
  for (int s = 0; s < kSessions; ++s) {
    EXPECT_TRUE(statuses[s].ok()) << statuses[s].error_message();
    EXPECT_EQ(concurrent[s].size(), static_cast<size_t>(kFrames));
    EXPECT_TRUE(SameUpdates(sequential[s], concurrent[s])) << "session " << s;
    EXPECT_TRUE(SameUpdates(sequential[s], Expected(s, kFrames, s + 1))) << "session " << s;
  }
}

TEST_P(ServerTest, ResumeAfterADroppedStreamContinuesWithoutLosingUpdates) {
  constexpr int kFrames = 10;
  StartServer();
  std::map<int64_t, v1::FrameUpdate> received;
  {
    grpc::ClientContext context;
    SetCaller(&context, "anonymous", "resumable");
    auto stream = stub_->Stream(&context);
    ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
    v1::StreamResponse response;
    ASSERT_TRUE(stream->Read(&response));
    ASSERT_EQ(response.opened().next_frame_index(), 0);
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, i))));
      ASSERT_TRUE(stream->Read(&response));
      received[response.update().index()] = response.update();
    }
    // Two more frames, then the connection "drops" before their updates are read.
    stream->Write(FrameRequest(MakeFrame(0, 3)));
    stream->Write(FrameRequest(MakeFrame(0, 4)));
    context.TryCancel();
    stream->Finish().IgnoreError();
  }
  ASSERT_TRUE(done_.WaitFor("resumable", 1));
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "resumable", &info).ok());
  EXPECT_EQ(info.state(), v1::SessionInfo::STATE_IDLE);

  grpc::ClientContext context;
  SetCaller(&context, "anonymous", "resumable");
  auto stream = stub_->Stream(&context);
  v1::StreamRequest resume = ResumeRequest();
  resume.mutable_resume()->set_last_received_index(received.rbegin()->first);
  ASSERT_TRUE(stream->Write(resume));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  ASSERT_TRUE(response.has_opened());
  EXPECT_TRUE(response.opened().resumed());
  const int64_t next = response.opened().next_frame_index();
  EXPECT_GE(next, 3);
  EXPECT_LE(next, 5);
  EXPECT_EQ(next, info.next_frame_index());
  std::thread writer([&] {
    for (int i = static_cast<int>(next); i < kFrames; ++i) stream->Write(FrameRequest(MakeFrame(0, i)));
    stream->WritesDone();
  });
  while (stream->Read(&response)) received[response.update().index()] = response.update();
  writer.join();
  ASSERT_TRUE(stream->Finish().ok());
  std::vector<v1::FrameUpdate> all;
  for (auto& [index, update] : received) all.push_back(update);
  EXPECT_TRUE(SameUpdates(all, Expected(0, kFrames)));
}

// A resume without last_received_index re-sends nothing: the stream carries on with the
// frames after next_frame_index.
TEST_P(ServerTest, ResumeWithoutLastReceivedIndexSendsOnlyNewUpdates) {
  StartServer();
  StreamOutcome first = Open("anonymous", TestConfig(), Frames(0, 0, 3), "plain-resume");
  ASSERT_TRUE(first.status.ok()) << first.status.error_message();
  ASSERT_EQ(first.updates.size(), 3u);
  ASSERT_TRUE(done_.WaitFor("plain-resume", 1));

  grpc::ClientContext context;
  SetCaller(&context, "anonymous", "plain-resume");
  StreamOutcome second = RunStream(stub_.get(), &context, ResumeRequest(), Frames(0, 3, 5));
  ASSERT_TRUE(second.status.ok()) << second.status.error_message();
  ASSERT_TRUE(second.opened.has_value());
  EXPECT_TRUE(second.opened->resumed());
  EXPECT_EQ(second.opened->next_frame_index(), 3);
  EXPECT_EQ(second.metadata_session_id, "plain-resume");
  const std::vector<v1::FrameUpdate> all = Expected(0, 5);
  EXPECT_TRUE(SameUpdates(second.updates, {all.begin() + 3, all.end()}));
}

// A resume refused because another stream is live changes nothing for that stream: the
// updates it already has are not queued again for it.
TEST_P(ServerTest, RefusedResumeResendsNothingToTheLiveStream) {
  StartServer();
  grpc::ClientContext live;
  SetCaller(&live, "anonymous", "busy-resend");
  auto stream = stub_->Stream(&live);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  ASSERT_TRUE(response.has_opened());
  // Two updates read: the first one's write has completed (one write in flight), so the
  // session keeps it for a resume.
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, i))));
    ASSERT_TRUE(stream->Read(&response));
    ASSERT_EQ(response.update().index(), i);
  }

  grpc::ClientContext second;
  SetCaller(&second, "anonymous", "busy-resend");
  v1::StreamRequest resume = ResumeRequest();
  resume.mutable_resume()->set_last_received_index(-1);  // "re-send every update you kept"
  StreamOutcome refused = RunStream(stub_.get(), &second, resume, {});
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_FALSE(refused.opened.has_value());

  // The rest of the live stream: the next frame's update alone.
  ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, 2))));
  stream->WritesDone();
  std::vector<v1::FrameUpdate> rest;
  while (stream->Read(&response)) rest.push_back(response.update());
  EXPECT_TRUE(stream->Finish().ok());
  EXPECT_TRUE(SameUpdates(rest, {Expected(0, 3)[2]}));
}

TEST_P(ServerTest, IdleSessionsExpireAndAreFreed) {
  ServerConfig config;
  config.limits.idle_timeout_s = 60;
  StartServer(config);
  ASSERT_TRUE(Open("anonymous", TestConfig(), Frames(0, 0, 2), "idle").status.ok());
  ASSERT_TRUE(done_.WaitFor("idle", 1));
  clock_.Advance(absl::Seconds(59));
  EXPECT_EQ(server_->ReapIdleSessions(), 0);
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "idle", &info).ok());
  EXPECT_DOUBLE_EQ(info.idle_s(), 59.0);
  clock_.Advance(absl::Seconds(2));
  EXPECT_EQ(server_->ReapIdleSessions(), 1);
  EXPECT_EQ(Get("anonymous", "idle", &info).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(server_->session_count(), 0);
}

TEST_P(ServerTest, ClosingALiveSessionAbortsItsStream) {
  StartServer();
  grpc::ClientContext context;
  SetCaller(&context, "anonymous", "to-close");
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  {
    grpc::ClientContext close_context;
    SetCaller(&close_context, "anonymous", "to-close");
    v1::CloseSessionResponse closed;
    ASSERT_TRUE(stub_->CloseSession(&close_context, v1::CloseSessionRequest(), &closed).ok());
  }
  while (stream->Read(&response)) {
  }
  grpc::Status status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_THAT(status.error_message(), HasSubstr("CloseSession"));
}

TEST_P(ServerTest, ShutdownFinishesTheFramesInFlight) {
  StartServer();
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  // Flow control may block the writer once frames are in flight: write from a thread.
  std::thread writer([&] {
    for (int i = 0; i < 6; ++i) {
      if (!stream->Write(FrameRequest(MakeFrame(0, i)))) break;
    }
  });
  ASSERT_TRUE(stream->Read(&response));  // at least one frame was accepted
  std::vector<v1::FrameUpdate> updates = {response.update()};
  std::thread shutdown([&] { server_->Shutdown(absl::Seconds(30)); });
  while (stream->Read(&response)) updates.push_back(response.update());
  grpc::Status status = stream->Finish();
  writer.join();
  shutdown.join();
  server_.reset();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
  // Every accepted frame's update arrived, in order. (gRPC's in-process transport closes at
  // Server::Shutdown and may drop the trailing message; a real connection keeps it.)
  if (GetParam() == Transport::kLoopback) {
    EXPECT_THAT(status.error_message(),
                HasSubstr(absl::StrCat("next_frame_index ", updates.size())));
  }
  EXPECT_TRUE(SameUpdates(updates, Expected(0, static_cast<int>(updates.size()))));
}

// ---- units ----------------------------------------------------------------------------------

TEST(ImageHeaderTest, ReadsPngAndJpegSizesWithoutDecoding) {
  cv::Mat image(48, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  std::vector<uchar> png, jpg;
  cv::imencode(".png", image, png);
  cv::imencode(".jpg", image, jpg);
  absl::StatusOr<ImageHeader> p = ReadImageHeader(std::string(png.begin(), png.end()));
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->format, ImageHeader::Format::kPng);
  EXPECT_EQ(p->width_px, 64);
  EXPECT_EQ(p->height_px, 48);
  absl::StatusOr<ImageHeader> j = ReadImageHeader(std::string(jpg.begin(), jpg.end()));
  ASSERT_TRUE(j.ok()) << j.status();
  EXPECT_EQ(j->format, ImageHeader::Format::kJpeg);
  EXPECT_EQ(j->width_px, 64);
  EXPECT_EQ(j->height_px, 48);
  EXPECT_FALSE(ReadImageHeader("GIF89a....").ok());
  EXPECT_FALSE(ReadImageHeader(std::string(png.begin(), png.begin() + 20)).ok());
  EXPECT_FALSE(ReadImageHeader(std::string(jpg.begin(), jpg.begin() + 30)).ok());
}

TEST(SessionIdTest, ValidatesAndGeneratesIds) {
  EXPECT_TRUE(ValidateSessionId("0b5c3c6e-8f7a-4d0e-9a51-3f1f6b2c9d10").ok());
  EXPECT_FALSE(ValidateSessionId("").ok());
  EXPECT_FALSE(ValidateSessionId(std::string(129, 'a')).ok());
  EXPECT_FALSE(ValidateSessionId("a/b").ok());
  std::set<std::string> ids;
  for (int i = 0; i < 100; ++i) {
    std::string id = RandomSessionId();
    EXPECT_EQ(id.size(), 32u);
    EXPECT_TRUE(ValidateSessionId(id).ok());
    ids.insert(id);
  }
  EXPECT_EQ(ids.size(), 100u);
}

TEST(ConfigTest, DefaultsAreValidAndBadValuesAreNamed) {
  ServerConfig config;
  EXPECT_TRUE(config.Validate().ok());
  EXPECT_EQ(config.listen_address, "127.0.0.1:50051");
  config.limits.max_frames_in_flight = 0;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("max_frames_in_flight"));
  config = ServerConfig();
  config.log_level = "loud";
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("log level"));
  config = ServerConfig();
  config.limits.idle_timeout_s = 0;
  EXPECT_FALSE(config.Validate().ok());
  config = ServerConfig();
  config.opencv_threads = -1;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("opencv_threads"));
  config = ServerConfig();
  config.malloc_retain_mib = -1;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("malloc_retain_mib"));
  config.malloc_retain_mib = 0;  // glibc's defaults
  EXPECT_TRUE(config.Validate().ok());
}

TEST(ConvertTest, FrameResultRoundTripsExactly) {
  std::vector<v1::FrameUpdate> updates = Expected(3, 4);
  for (const v1::FrameUpdate& update : updates) {
    absl::StatusOr<FrameResult> result = convert::FromProto(update);
    ASSERT_TRUE(result.ok());
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(convert::ToProto(*result), update));
  }
  EXPECT_THAT(convert::ToJsonLine(updates[0]), HasSubstr("\"status\":\"FRAME_STATUS_REFERENCE\""));
  EXPECT_EQ(convert::ToJsonLine(updates[0]).find('\n'), std::string::npos);
}

// Why a frame got its motion travels as enums, each value both ways.
TEST(ConvertTest, MotionDiagnosisRoundTrips) {
  FrameResult r;
  r.status = FrameStatus::kReference;
  r.motion_source = MotionSource::kRegistration3d;
  r.epipolar_failure = MotionFailure::kTooFewScalePoints;
  r.registration_failure = MotionFailure::kNone;
  r.reference_reason = ReferenceReason::kEpipolarLost;
  const v1::FrameUpdate update = convert::ToProto(r);
  EXPECT_EQ(update.motion_source(), v1::MOTION_SOURCE_REGISTRATION_3D);
  EXPECT_EQ(update.epipolar_failure(), v1::MOTION_FAILURE_TOO_FEW_SCALE_POINTS);
  EXPECT_EQ(update.reference_reason(), v1::REFERENCE_REASON_EPIPOLAR_LOST);
  EXPECT_THAT(convert::ToJsonLine(update), HasSubstr("\"motion_source\":\"MOTION_SOURCE_REGISTRATION_3D\""));
  for (int f = 0; f <= static_cast<int>(MotionFailure::kInlierFractionTooLow); ++f) {
    const auto failure = static_cast<MotionFailure>(f);
    EXPECT_EQ(convert::MotionFailureFromProto(convert::ToProto(failure)), failure) << MotionFailureName(failure);
  }
  for (int s = 0; s <= static_cast<int>(MotionSource::kRegistration3d); ++s) {
    const auto source = static_cast<MotionSource>(s);
    EXPECT_EQ(convert::MotionSourceFromProto(convert::ToProto(source)), source) << MotionSourceName(source);
  }
  for (int k = 0; k <= static_cast<int>(ReferenceReason::kRelocalised); ++k) {
    const auto reason = static_cast<ReferenceReason>(k);
    EXPECT_EQ(convert::ReferenceReasonFromProto(convert::ToProto(reason)), reason) << ReferenceReasonName(reason);
  }
}

}  // namespace
}  // namespace haustra::server
