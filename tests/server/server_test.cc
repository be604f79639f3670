// The Reconstruction service end to end, with a deterministic fake pipeline, over both an
// in-process channel and a loopback port (127.0.0.1:0): every RPC, every error status, identity
// isolation, concurrency, resume after a dropped stream, idle expiry, graceful drain.
#include <atomic>
#include <condition_variable>
#include <limits>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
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
#include <opencv2/imgproc.hpp>
#include <spdlog/sinks/null_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "haustra/v1/haustra.grpc.pb.h"
#include "proto/convert/convert.h"
#include "server/cpu_share.h"
#include "server/image_header.h"
#include "server/image_integrity.h"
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

// Equal but for the stage timings (the server adds its measured "decode" time; the test
// EveryUpdateReportsItsDecodeTimeFirst checks it).
bool SameUpdate(const v1::FrameUpdate& a, const v1::FrameUpdate& b) {
  google::protobuf::util::MessageDifferencer differencer;
  differencer.IgnoreField(v1::FrameUpdate::descriptor()->FindFieldByName("timings"));
  return differencer.Compare(a, b);
}

bool SameUpdates(const std::vector<v1::FrameUpdate>& a, const std::vector<v1::FrameUpdate>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!SameUpdate(a[i], b[i])) return false;
  }
  return true;
}

struct StreamOutcome {
  grpc::Status status;
  std::optional<v1::SessionOpened> opened;
  std::vector<v1::FrameUpdate> updates;
  std::string metadata_session_id;
  std::string trailing_session_id;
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
  it = context->GetServerTrailingMetadata().find(kSessionIdMetadataKey);
  if (it != context->GetServerTrailingMetadata().end()) {
    outcome.trailing_session_id = std::string(it->second.data(), it->second.size());
  }
  return outcome;
}

using ClientStream = grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>;

// Resumes on `stream` saying that updates up to last_received_index arrived; returns the
// server's next_frame_index (-1 when no `opened` with resumed = true came back).
int64_t SendResume(ClientStream* stream, int64_t last_received_index) {
  v1::StreamRequest resume = ResumeRequest();
  resume.mutable_resume()->set_last_received_index(last_received_index);
  v1::StreamResponse response;
  if (!stream->Write(resume) || !stream->Read(&response) || !response.has_opened() ||
      !response.opened().resumed()) {
    return -1;
  }
  return response.opened().next_frame_index();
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

// Holds the frames from a given index on in the pipeline until opened: frames in flight on
// demand, not by timing.
class FrameGate {
 public:
  explicit FrameGate(int64_t from_index) : from_index_(from_index) {}
  void WaitIfGated(int64_t index) {
    if (index < from_index_) return;
    std::unique_lock<std::mutex> lock(mu_);
    ++held_;
    cv_.notify_all();
    cv_.wait(lock, [&] { return open_; });
  }
  // Blocks until a frame at or past from_index has reached the gate (it was accepted).
  void WaitUntilHolding() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return held_ > 0; });
  }
  void Open() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      open_ = true;
    }
    cv_.notify_all();
  }

 private:
  const int64_t from_index_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = false;
  int held_ = 0;
};

// The fake pipeline with a hook run before each frame (a gate, a delay).
class HookedReconstructor final : public Reconstructor {
 public:
  HookedReconstructor(std::unique_ptr<Reconstructor> inner, std::function<void(int64_t)> hook)
      : inner_(std::move(inner)), hook_(std::move(hook)) {}
  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override {
    hook_(frame.index);
    return inner_->ProcessFrame(frame);
  }
  ReconstructionModel Model() const override { return inner_->Model(); }
  std::string_view pipeline_name() const override { return inner_->pipeline_name(); }

 private:
  std::unique_ptr<Reconstructor> inner_;
  std::function<void(int64_t)> hook_;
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
    // The fake pipeline costs microseconds, not the 50 ms a frame admission assumes before
    // measuring: off but where a test is about it.
    if (!admission_) config.limits.admission_target_utilization = 0.0;
    ServiceDeps deps;
    deps.factory = testing::MakeFakeReconstructor;
    if (gate_) before_frame_ = [gate = gate_.get()](int64_t index) { gate->WaitIfGated(index); };
    if (before_frame_) {
      deps.factory = [hook = before_frame_](std::string_view pipeline, const Camera& camera,
                                            const LightCalibration& light,
                                            const PipelineOptions& options)
          -> absl::StatusOr<std::unique_ptr<Reconstructor>> {
        absl::StatusOr<std::unique_ptr<Reconstructor>> inner =
            testing::MakeFakeReconstructor(pipeline, camera, light, options);
        if (!inner.ok()) return inner.status();
        return std::make_unique<HookedReconstructor>(*std::move(inner), hook);
      };
    }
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
    deps.release_memory = [this] { ++memory_releases_; };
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
  std::unique_ptr<FrameGate> gate_;  // set before StartServer to hold frames in the pipeline
  std::function<void(int64_t)> before_frame_;  // set before StartServer: run before each frame
  bool admission_ = false;  // set before StartServer: admission control as configured
  std::atomic<int> memory_releases_{0};  // calls of ServiceDeps::release_memory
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
  EXPECT_EQ(info.limits().first_message_timeout_s(), config.limits.first_message_timeout_s);
  EXPECT_EQ(info.limits().keepalive_time_s(), config.limits.keepalive_time_s);
  EXPECT_EQ(info.limits().keepalive_timeout_s(), config.limits.keepalive_timeout_s);
  EXPECT_EQ(info.limits().max_model_trajectory_points(), config.limits.max_model_trajectory_points);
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
  EXPECT_EQ(out.opened->session_id(), out.trailing_session_id);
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

// Freed sessions' memory goes back to the system: the reaper trims after the session count
// falls (twice: the session may be freed after the tick that saw it go), and not otherwise.
TEST_P(ServerTest, MemoryIsReleasedAfterASessionCloses) {
  ServerConfig config;
  config.limits.first_message_timeout_s = 0.4;  // the reaper's period: 0.1 s
  StartServer(config);
  ASSERT_TRUE(Open("alice", TestConfig(), Frames(0, 0, 3), "alice-1").status.ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_EQ(memory_releases_, 0);
  v1::CloseSessionResponse closed;
  grpc::ClientContext context;
  SetCaller(&context, "alice", "alice-1");
  ASSERT_TRUE(stub_->CloseSession(&context, v1::CloseSessionRequest(), &closed).ok());
  for (int i = 0; i < 100 && memory_releases_ < 2; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(memory_releases_, 2);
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

// A session longer than max_model_trajectory_points: every k-th pose and the last, k the
// least stride that fits (10 poses, at most 4: k = 3, frames 0, 3, 6, 9).
TEST_P(ServerTest, ModelTrajectoryOfALongSessionIsStrided) {
  ServerConfig config;
  config.limits.max_model_trajectory_points = 4;
  StartServer(config);
  ASSERT_TRUE(Open("anonymous", TestConfig(), Frames(0, 0, 10), "model-2").status.ok());
  std::vector<v1::ModelChunk> chunks;
  ASSERT_TRUE(Model("anonymous", "model-2", &chunks).ok());
  absl::StatusOr<ReconstructionModel> model = convert::FromChunks(chunks);
  ASSERT_TRUE(model.ok()) << model.status();
  ReconstructionModel expected;
  Expected(0, 10, 1, &expected);
  EXPECT_EQ(chunks[0].header().trajectory_stride(), 3);
  EXPECT_EQ(chunks[0].header().session_pose_count(), 10);
  ASSERT_EQ(model->trajectory.size(), 4u);
  const std::vector<size_t> frames = {0, 3, 6, 9};
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(model->trajectory[i].index, expected.trajectory[frames[i]].index);
    EXPECT_TRUE(model->trajectory[i].world_from_frame.isApprox(
        expected.trajectory[frames[i]].world_from_frame, 0.0));
  }
  EXPECT_EQ(model->folds.size(), expected.folds.size());
  // Within the limit: every pose, stride 1.
  config.limits.max_model_trajectory_points = 10;
  server_->Shutdown(absl::Seconds(5));
  StartServer(config);
  ASSERT_TRUE(Open("anonymous", TestConfig(), Frames(0, 0, 10), "model-3").status.ok());
  chunks.clear();
  ASSERT_TRUE(Model("anonymous", "model-3", &chunks).ok());
  EXPECT_EQ(chunks[0].header().trajectory_stride(), 1);
  EXPECT_EQ(chunks[0].header().trajectory_count(), 10);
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

// A request error after the session opened ends the stream only after the updates of the
// frames accepted before it (the proto's "exactly one update per accepted frame").
TEST_P(ServerTest, SecondOpenOnAStreamIsInvalidAfterTheAcceptedFramesUpdates) {
  StartServer();
  std::vector<v1::StreamRequest> requests = Frames(0, 0, 3);
  requests.push_back(OpenRequest(TestConfig()));
  StreamOutcome out = Open("anonymous", TestConfig(), requests, "second-open");
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(out.opened.has_value());
  EXPECT_TRUE(SameUpdates(out.updates, Expected(0, 3)));
  EXPECT_EQ(out.trailing_session_id, "second-open");
  // The session lives on: a resume continues it.
  grpc::ClientContext context;
  SetCaller(&context, "anonymous", "second-open");
  StreamOutcome resumed = RunStream(stub_.get(), &context, ResumeRequest(), Frames(0, 3, 4));
  ASSERT_TRUE(resumed.status.ok()) << resumed.status.error_message();
  EXPECT_TRUE(SameUpdates(resumed.updates, {Expected(0, 4)[3]}));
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

  // Light calibrations that would make every depth NaN or negative, each field named.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  struct BadLight {
    double c, gamma, offset_x;
    const char* field;
  };
  for (const BadLight& bad : {BadLight{-1.0, 0.0, 0.0, "config.light.c"},
                              BadLight{nan, 0.0, 0.0, "config.light.c"},
                              BadLight{0.0, 0.0, 0.0, "config.light.c"},
                              BadLight{500.0, nan, 0.0, "config.light.gamma"},
                              BadLight{500.0, -2.2, 0.0, "config.light.gamma"},
                              BadLight{500.0, 2.2, inf, "config.light.light_offset_mm"}}) {
    v1::SessionConfig config = TestConfig();
    config.mutable_light()->set_c(bad.c);
    config.mutable_light()->set_gamma(bad.gamma);
    config.mutable_light()->mutable_light_offset_mm()->set_x(bad.offset_x);
    out = Open("anonymous", config, {});
    EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad.field;
    EXPECT_THAT(out.status.error_message(), HasSubstr(bad.field));
  }

  // Kannala-Brandt takes exactly 4 distortion values: none is as wrong as three.
  for (int n : {0, 3, 5}) {
    v1::SessionConfig config = TestConfig();
    config.mutable_camera()->set_model(v1::Camera::MODEL_KANNALA_BRANDT);
    for (int i = 0; i < n; ++i) config.mutable_camera()->add_distortion(0.0);
    out = Open("anonymous", config, {});
    EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << n << " values";
    EXPECT_THAT(out.status.error_message(), HasSubstr("camera.distortion"));
  }

  // A camera mask must be a whole PNG.
  std::vector<uchar> mask;
  cv::imencode(".png", cv::Mat(kSize, kSize, CV_8UC1, cv::Scalar(255)), mask);
  v1::SessionConfig cut_mask = TestConfig();
  cut_mask.mutable_camera()->set_mask_png(std::string(mask.begin(), mask.end() - 10));
  out = Open("anonymous", cut_mask, {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("config.camera.mask_png: PNG is truncated"));

  // Dense depth is not provided yet: refused, not silently ignored.
  v1::SessionConfig dense = TestConfig();
  dense.mutable_options()->set_dense_depth(true);
  out = Open("anonymous", dense, {});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::UNIMPLEMENTED);
  EXPECT_THAT(out.status.error_message(), HasSubstr("dense_depth"));

  out = Open("anonymous", TestConfig(), {}, "bad id with spaces");
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(server_->session_count(), 0);

  // A usable light calibration opens (gamma and albedo 0 mean 1).
  v1::SessionConfig good_light = TestConfig();
  good_light.mutable_light()->set_c(500.0);
  EXPECT_TRUE(Open("anonymous", good_light, {}).status.ok());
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

// A resume takes the session over from a stream the server still believes live (a dropped
// connection not noticed yet): the old stream ends ABORTED, the new one gets every update the
// old one had not delivered, and carries on.
TEST_P(ServerTest, ResumeTakesOverALiveStream) {
  constexpr int kFrames = 5;
  StartServer();
  grpc::ClientContext first;
  SetCaller(&first, "anonymous", "busy");
  auto old_stream = stub_->Stream(&first);
  ASSERT_TRUE(old_stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(old_stream->Read(&response));  // opened: the stream is attached now
  ASSERT_TRUE(old_stream->Write(FrameRequest(MakeFrame(0, 0))));
  ASSERT_TRUE(old_stream->Read(&response));
  ASSERT_EQ(response.update().index(), 0);
  // Two more frames whose updates this client never reads: its network "dropped".
  old_stream->Write(FrameRequest(MakeFrame(0, 1)));
  old_stream->Write(FrameRequest(MakeFrame(0, 2)));

  grpc::ClientContext second;
  SetCaller(&second, "anonymous", "busy");
  auto stream = stub_->Stream(&second);
  const int64_t next = SendResume(stream.get(), 0);
  EXPECT_GE(next, 1);
  EXPECT_LE(next, 3);

  // The old stream ends ABORTED, saying why.
  while (old_stream->Read(&response)) {
  }
  grpc::Status old_status = old_stream->Finish();
  EXPECT_EQ(old_status.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_THAT(old_status.error_message(), HasSubstr("taken over"));

  std::thread writer([&] {
    for (int i = static_cast<int>(next); i < kFrames; ++i) {
      stream->Write(FrameRequest(MakeFrame(0, i)));
    }
    stream->WritesDone();
  });
  std::vector<v1::FrameUpdate> updates;
  while (stream->Read(&response)) updates.push_back(response.update());
  writer.join();
  ASSERT_TRUE(stream->Finish().ok());
  const std::vector<v1::FrameUpdate> all = Expected(0, kFrames);
  EXPECT_TRUE(SameUpdates(updates, {all.begin() + 1, all.end()}));
}

TEST_P(ServerTest, StreamWithoutAFirstRequestTimesOut) {
  ServerConfig config;
  config.limits.first_message_timeout_s = 5;
  StartServer(config);
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  std::atomic<bool> finished{false};
  std::thread reaper([&] {
    // The clock runs on (the server may see the call after a first Advance).
    while (!finished) {
      clock_.Advance(absl::Seconds(1));
      server_->TimeOutUnopenedStreams();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });
  v1::StreamResponse response;
  EXPECT_FALSE(stream->Read(&response));
  grpc::Status status = stream->Finish();
  finished = true;
  reaper.join();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  EXPECT_THAT(status.error_message(), HasSubstr("first request"));
}

TEST_P(ServerTest, OpenedStreamsDoNotTimeOut) {
  ServerConfig config;
  config.limits.first_message_timeout_s = 5;
  StartServer(config);
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  clock_.Advance(absl::Seconds(60));
  EXPECT_EQ(server_->TimeOutUnopenedStreams(), 0);
  ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, 0))));
  ASSERT_TRUE(stream->Read(&response));
  EXPECT_TRUE(SameUpdate(response.update(), Expected(0, 1)[0]));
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
  EXPECT_TRUE(SameUpdates(out.updates, Expected(0, 1)));  // frame 0 was accepted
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
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", FrameImage(0, 4), jpeg);
  v1::Frame cut_jpeg;
  cut_jpeg.set_image(std::string(jpeg.begin(), jpeg.begin() + jpeg.size() / 2));
  cut_jpeg.set_index(4);
  const std::string png = Png(FrameImage(0, 5));
  v1::Frame cut_png;
  cut_png.set_image(png.substr(0, png.size() - 20));
  cut_png.set_index(5);
  std::vector<v1::StreamRequest> frames = {FrameRequest(MakeFrame(0, 0)), FrameRequest(garbage),
                                           FrameRequest(white), FrameRequest(wrong_size),
                                           FrameRequest(cut_jpeg), FrameRequest(cut_png)};
  for (int i = 6; i < 8; ++i) frames.push_back(FrameRequest(MakeFrame(0, i)));
  StreamOutcome out = Open("anonymous", TestConfig(), frames, "bad-frames");
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.updates.size(), 8u);
  for (int i = 1; i <= 5; ++i) {
    EXPECT_EQ(out.updates[i].index(), i);
    EXPECT_EQ(out.updates[i].status(), v1::FRAME_STATUS_ERROR);
    EXPECT_EQ(out.updates[i].error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
    // Every Transform has its 16 values, the identity where there is no pose.
    EXPECT_FALSE(out.updates[i].has_pose());
    EXPECT_EQ(out.updates[i].ref_from_frame().m_size(), 16);
    EXPECT_EQ(out.updates[i].world_from_frame().m_size(), 16);
    EXPECT_EQ(out.updates[i].best_ref_from_frame().m_size(), 16);
  }
  EXPECT_THAT(out.updates[1].error().message(), HasSubstr("neither PNG nor JPEG"));
  EXPECT_THAT(out.updates[2].error().message(), HasSubstr("rejects white"));
  EXPECT_THAT(out.updates[3].error().message(), HasSubstr("16 x 16"));
  EXPECT_THAT(out.updates[4].error().message(), HasSubstr("JPEG is truncated or corrupt"));
  EXPECT_THAT(out.updates[5].error().message(), HasSubstr("PNG is truncated"));
  EXPECT_EQ(out.updates[6].status(), v1::FRAME_STATUS_OK);
  EXPECT_EQ(out.updates[7].status(), v1::FRAME_STATUS_OK);
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "bad-frames", &info).ok());
  EXPECT_EQ(info.frames_processed(), 8);
  EXPECT_EQ(info.frames_failed(), 5);
}

TEST_P(ServerTest, DecreasingFrameIndexIsInvalidAfterTheAcceptedFramesUpdates) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(),
                           {FrameRequest(MakeFrame(0, 0)), FrameRequest(MakeFrame(0, 5)),
                            FrameRequest(MakeFrame(0, 3))});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("expects an index >= 6"));
  ASSERT_EQ(out.updates.size(), 2u);
  EXPECT_EQ(out.updates[0].index(), 0);
  EXPECT_EQ(out.updates[1].index(), 5);
}

TEST_P(ServerTest, FrameIndexAndTimestampAreValidated) {
  StartServer();
  v1::Frame last = MakeFrame(0, 1);
  last.set_index(std::numeric_limits<int64_t>::max());
  StreamOutcome out = Open("anonymous", TestConfig(), {FrameRequest(MakeFrame(0, 0)),
                                                       FrameRequest(last)}, "huge-index");
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("frame.index"));
  EXPECT_EQ(out.updates.size(), 1u);
  v1::SessionInfo info;
  ASSERT_TRUE(Get("anonymous", "huge-index", &info).ok());
  EXPECT_EQ(info.next_frame_index(), 1);  // no wrap to a negative index

  v1::Frame no_time = MakeFrame(0, 0);
  no_time.set_timestamp_s(std::numeric_limits<double>::quiet_NaN());
  out = Open("anonymous", TestConfig(), {FrameRequest(no_time)});
  EXPECT_EQ(out.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(out.status.error_message(), HasSubstr("frame.timestamp_s"));
}

TEST_P(ServerTest, EveryUpdateReportsItsDecodeTimeFirst) {
  StartServer();
  StreamOutcome out = Open("anonymous", TestConfig(), Frames(0, 0, 3));
  ASSERT_TRUE(out.status.ok()) << out.status.error_message();
  ASSERT_EQ(out.updates.size(), 3u);
  for (const v1::FrameUpdate& update : out.updates) {
    ASSERT_GE(update.timings_size(), 1);
    EXPECT_EQ(update.timings(0).stage(), "decode");
    EXPECT_GE(update.timings(0).ms(), 0.0);
  }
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
    // The window a client keeps (SessionOpened.max_frames_in_flight): the server's limit.
    EXPECT_EQ(response.opened().max_frames_in_flight(), ServerConfig().limits.max_frames_in_flight);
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
  const int64_t next = SendResume(stream.get(), received.rbegin()->first);
  v1::StreamResponse response;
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

TEST_P(ServerTest, ShutdownGraceRunningOutEndsStreamsUnavailableNamingTheFramesLeft) {
  // gRPC's in-process transport closes at Server::Shutdown and may drop the final status.
  if (GetParam() != Transport::kLoopback) GTEST_SKIP() << "needs a real connection";
  gate_ = std::make_unique<FrameGate>(2);
  StartServer();
  grpc::ClientContext context;
  auto stream = stub_->Stream(&context);
  ASSERT_TRUE(stream->Write(OpenRequest(TestConfig())));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(stream->Write(FrameRequest(MakeFrame(0, i))));
  std::vector<v1::FrameUpdate> updates;
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(stream->Read(&response));
    updates.push_back(response.update());
  }
  // Frame 2 is held in the pipeline; a shutdown without grace cannot wait for it.
  gate_->WaitUntilHolding();
  std::thread shutdown([&] { server_->Shutdown(absl::ZeroDuration()); });
  while (stream->Read(&response)) updates.push_back(response.update());
  grpc::Status status = stream->Finish();
  gate_->Open();
  shutdown.join();
  server_.reset();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_THAT(status.error_message(), HasSubstr("grace ran out: 1 accepted frames got no update"));
  EXPECT_TRUE(SameUpdates(updates, Expected(0, 2)));
}

// Admission control: a session sending at full speed through a slow pipeline (0.1 s a frame)
// fills what the server admits (2 workers x 0.3: 8 frames / s x 0.1 s, and a new session's
// 5 x 0.1 s beside it, is over 0.6 worker-s / s); a new session is refused RESOURCE_EXHAUSTED
// "at capacity", the capacity health name turns NOT_SERVING and ServerInfo's load says why;
// once that session closes, the new one is admitted.
TEST_P(ServerTest, AdmissionRefusesWhatTheServerCannotServe) {
  before_frame_ = [](int64_t) { std::this_thread::sleep_for(std::chrono::milliseconds(100)); };
  admission_ = true;
  ServerConfig config;
  config.limits.admission_target_utilization = 0.3;
  config.limits.first_message_timeout_s = 0.4;  // the reaper (and capacity health) every 0.1 s
  StartServer(config);
  ASSERT_TRUE(Open("alice", TestConfig(), Frames(0, 0, 8), "busy").status.ok());
  StreamOutcome refused = Open("bob", TestConfig(), Frames(0, 0, 1), "new-1");
  EXPECT_EQ(refused.status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_THAT(refused.status.error_message(), HasSubstr("at capacity"));
  EXPECT_THAT(refused.status.error_message(), HasSubstr("retry here after 5 s"));
  auto health = grpc::health::v1::Health::NewStub(channel_);
  grpc::health::v1::HealthCheckResponse::ServingStatus capacity =
      grpc::health::v1::HealthCheckResponse::UNKNOWN;
  for (int i = 0; i < 100 && capacity != grpc::health::v1::HealthCheckResponse::NOT_SERVING; ++i) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(kCapacityServiceName);
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(health->Check(&context, request, &response).ok());
    capacity = response.status();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_EQ(capacity, grpc::health::v1::HealthCheckResponse::NOT_SERVING);
  {
    grpc::ClientContext context;
    v1::ServerInfo info;
    ASSERT_TRUE(stub_->GetServerInfo(&context, v1::GetServerInfoRequest(), &info).ok());
    EXPECT_TRUE(info.load().measured());
    EXPECT_EQ(info.load().sessions(), 1);
    EXPECT_GT(info.load().demand(), info.load().capacity());
    EXPECT_DOUBLE_EQ(info.load().capacity(), 0.6);
    EXPECT_GE(info.load().worker_ms_per_frame(), 100.0);
    EXPECT_EQ(info.load().spare_sessions(), 0);
  }
  v1::CloseSessionResponse closed;
  grpc::ClientContext context;
  SetCaller(&context, "alice", "busy");
  ASSERT_TRUE(stub_->CloseSession(&context, v1::CloseSessionRequest(), &closed).ok());
  EXPECT_TRUE(Open("bob", TestConfig(), Frames(0, 0, 1), "new-2").status.ok());
}

// ---- units ----------------------------------------------------------------------------------

TEST(LoadMeterTest, AdmitsWhatFitsBesideTheMeasuredSessions) {
  LoadMeter meter(LoadOptions{.workers = 1, .target_utilization = 0.75, .assumed_fps = 5.0});
  const absl::Time t0 = absl::FromUnixSeconds(1000);
  {
    // Nothing measured: 0.05 s a frame (the prior) at 5 frames / s, three sessions fill 0.75.
    std::vector<std::shared_ptr<SessionLoad>> early;
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(meter.Admit(1'000'000, t0).ok()) << i;
      early.push_back(meter.AddSession(1'000'000));
    }
    EXPECT_EQ(meter.Admit(1'000'000, t0).code(), absl::StatusCode::kResourceExhausted);
    EXPECT_FALSE(meter.Snapshot(t0).measured);
  }
  std::shared_ptr<SessionLoad> a = meter.AddSession(10'000);
  for (int i = 0; i < 50; ++i) {  // 10 frames / s for 5 s, 0.05 s each
    const absl::Time at = t0 + absl::Milliseconds(100 * i);
    a->FrameAccepted(at);
    a->FrameProcessed(absl::Milliseconds(50));
    meter.FrameDone(10'000, absl::Milliseconds(50), absl::Milliseconds(i == 49 ? 45 : 20), at);
  }
  const absl::Time now = t0 + absl::Seconds(5);
  EXPECT_NEAR(a->Fps(now, meter.options()), 10.0, 1e-9);
  const LoadSnapshot load = meter.Snapshot(now);
  EXPECT_TRUE(load.measured);
  EXPECT_EQ(load.sessions, 1);
  EXPECT_NEAR(load.frames_per_s, 10.0, 1e-9);
  EXPECT_NEAR(load.demand, 0.5, 1e-9);
  EXPECT_NEAR(load.capacity, 0.75, 1e-12);
  EXPECT_NEAR(load.worker_ms_per_frame, 50.0, 1e-9);
  EXPECT_NEAR(load.latency_p99_ms, 45.0, 1e-9);  // the 99th of 50 is the largest
  EXPECT_EQ(load.spare_sessions, 1);  // (0.75 - 0.5) / (5 x 0.05)
  // A session of the same size at 5 frames / s fits (0.5 + 0.25); one of four times the pixels
  // (twice the cost: the square root of the pixel ratio) does not.
  EXPECT_TRUE(meter.Admit(10'000, now).ok());
  const absl::Status refused = meter.Admit(40'000, now);
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(refused.message(), HasSubstr("at capacity"));
  // Frames 80 ms from acceptance to update (64: enough to judge by): over the 60 ms admission
  // allows, whatever fits.
  for (int i = 0; i < 64; ++i) {
    meter.FrameDone(10'000, absl::Milliseconds(50), absl::Milliseconds(80), now);
  }
  const absl::Status slow = meter.Admit(10'000, now);
  EXPECT_EQ(slow.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_THAT(slow.message(), HasSubstr("80 ms from acceptance to update"));
  EXPECT_TRUE(meter.Admit(10'000, now + absl::Seconds(6)).ok());  // older than the window
  // The session gone, its demand goes with it.
  a.reset();
  EXPECT_TRUE(meter.Admit(40'000, now).ok());
  EXPECT_EQ(meter.Snapshot(now).sessions, 0);
}

// A process that takes cores beside the server takes them from the capacity: 2 workers, one
// core left free by the others, so 0.75 worker-seconds per second (three sessions on the prior)
// instead of 1.5 (six).
TEST(LoadMeterTest, CapacityCountsNoMoreWorkersThanTheFreeCores) {
  LoadMeter meter(LoadOptions{.workers = 2, .target_utilization = 0.75, .assumed_fps = 5.0});
  const absl::Time t0 = absl::FromUnixSeconds(1000);
  EXPECT_NEAR(meter.Snapshot(t0).capacity, 1.5, 1e-12);
  meter.SetFreeCores(1.0);
  EXPECT_NEAR(meter.Snapshot(t0).capacity, 0.75, 1e-12);
  std::vector<std::shared_ptr<SessionLoad>> held;
  for (int i = 0; i < 3; ++i) {
    absl::StatusOr<std::shared_ptr<SessionLoad>> admitted = meter.AdmitSession(1'000'000, t0);
    ASSERT_TRUE(admitted.ok()) << i;
    held.push_back(*std::move(admitted));
  }
  EXPECT_EQ(meter.Admit(1'000'000, t0).code(), absl::StatusCode::kResourceExhausted);
  meter.SetFreeCores(8.0);  // more free cores than workers: the workers bound it
  EXPECT_NEAR(meter.Snapshot(t0).capacity, 1.5, 1e-12);
  EXPECT_TRUE(meter.Admit(1'000'000, t0).ok());
}

// What other processes use, from /proc/stat's "cpu" line and /proc/self/stat's utime + stime.
TEST(CpuShareTest, OtherProcessesCoresFromProcTexts) {
  const auto before = ParseMachineTimes("cpu  100 0 50 800 50 0 0 0 0 0\ncpu0 50 0 25 400 25 0 0 0 0 0\n");
  ASSERT_TRUE(before.has_value());
  EXPECT_DOUBLE_EQ(before->machine_busy_ticks, 150.0);  // all but idle and iowait
  EXPECT_DOUBLE_EQ(before->machine_total_ticks, 1000.0);
  // 2 cores, 100 ticks each later: 120 more busy ticks, 20 of them the server's own.
  auto after = ParseMachineTimes("cpu  200 0 70 880 50 0 0 0 0 0\n");
  ASSERT_TRUE(after.has_value());
  CpuTimes b = *before, a = *after;
  b.self_ticks = 30.0;
  a.self_ticks = 50.0;
  EXPECT_DOUBLE_EQ(OtherProcessesCores(b, a, 2), 1.0);
  EXPECT_DOUBLE_EQ(OtherProcessesCores(b, b, 2), 0.0);
  EXPECT_FALSE(ParseMachineTimes("intr 1 2 3\n").has_value());
  const auto self = ParseSelfTicks("4242 (haustra server) S 1 2 3 4 5 6 7 8 9 10 111 22 0 0 20 0");
  ASSERT_TRUE(self.has_value());
  EXPECT_DOUBLE_EQ(*self, 133.0);  // utime 111 + stime 22, the command's space skipped
  EXPECT_FALSE(ParseSelfTicks("no parenthesis here").has_value());
}

// A session's rate: frames over the last 5 s, or since its first frame (at least 1 s, and at
// least the assumed rate while younger than 5 s).
TEST(LoadMeterTest, SessionRateIsOverTheWindow) {
  const LoadOptions options;
  SessionLoad s(100, options.prior_worker_s);
  const absl::Time t0 = absl::FromUnixSeconds(1000);
  EXPECT_EQ(s.Fps(t0, options), options.assumed_fps);  // nothing yet
  for (int i = 0; i < 3; ++i) s.FrameAccepted(t0 + absl::Milliseconds(10 * i));
  // Younger than the window: at least the assumed rate.
  EXPECT_NEAR(s.Fps(t0 + absl::Milliseconds(20), options), options.assumed_fps, 1e-9);
  for (int i = 3; i < 30; ++i) s.FrameAccepted(t0 + absl::Milliseconds(10 * i));
  EXPECT_NEAR(s.Fps(t0 + absl::Milliseconds(300), options), 30.0, 1e-9);  // a burst: over 1 s
  EXPECT_NEAR(s.Fps(t0 + absl::Seconds(3), options), 10.0, 1e-9);
  EXPECT_NEAR(s.Fps(t0 + absl::Seconds(6), options), 0.0, 1e-9);  // all older than the window
}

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

std::string Encoded(const cv::Mat& image, const std::string& ext) {
  std::vector<uchar> bytes;
  cv::imencode(ext, image, bytes);
  return std::string(bytes.begin(), bytes.end());
}

// A truncated or corrupt PNG / JPEG is refused with a reason before decoding, and no codec
// writes to stderr on the way.
TEST(ImageIntegrityTest, TruncatedAndCorruptImagesAreRefusedSilently) {
  cv::Mat image(96, 128, CV_8UC3);
  cv::randu(image, 0, 255);
  cv::GaussianBlur(image, image, cv::Size(5, 5), 2.0);
  for (const std::string ext : {".png", ".jpg"}) {
    for (const cv::Mat& version : {image, cv::Mat(image.rowRange(0, 48))}) {
      SCOPED_TRACE(ext);
      const std::string bytes = Encoded(version, ext);
      const ImageHeader::Format format =
          ext == ".png" ? ImageHeader::Format::kPng : ImageHeader::Format::kJpeg;
      EXPECT_TRUE(CheckImageIntegrity(bytes, format).ok());
      ::testing::internal::CaptureStderr();
      for (double keep : {0.1, 0.5, 0.99}) {
        const std::string cut = bytes.substr(0, static_cast<size_t>(bytes.size() * keep));
        absl::Status status = CheckImageIntegrity(cut, format);
        EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << keep;
        EXPECT_THAT(std::string(status.message()), HasSubstr("truncated")) << keep;
        absl::StatusOr<cv::Mat> decoded = DecodeFrame(cut, version.cols, version.rows);
        EXPECT_FALSE(decoded.ok()) << keep;
      }
      std::string flipped = bytes;
      flipped[bytes.size() / 2] = static_cast<char>(~flipped[bytes.size() / 2]);
      flipped[bytes.size() / 2 + 1] = static_cast<char>(0xFF);  // a marker where data was
      flipped[bytes.size() / 2 + 2] = static_cast<char>(0xD9);
      EXPECT_FALSE(DecodeFrame(flipped, version.cols, version.rows).ok());
      EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
    }
  }
}

// Every frame of the shared sets (PNG and JPEG, from cameras and renderers) passes the check
// and decodes as cv::imread reads it.
TEST(ImageIntegrityTest, RealFramesPass) {
  if (!std::filesystem::exists(std::string(HAUSTRA_SHARED_DATA_DIR) + "/real")) {
    GTEST_SKIP() << "shared data not found at " << HAUSTRA_SHARED_DATA_DIR;
  }
  int checked = 0;
  for (const std::string set : {"real/c3vd-desc-19", "real/sinus-endoscopy-35",
                                "real/simcol3d-10", "blender-dev/dev-960"}) {
    const std::string dir = std::string(HAUSTRA_SHARED_DATA_DIR) + "/" + set + "/frames";
    std::vector<cv::String> files;
    cv::glob(dir, files);
    for (const cv::String& file : files) {
      std::ifstream in(file, std::ios::binary);
      const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      absl::StatusOr<ImageHeader> header = ReadImageHeader(bytes);
      ASSERT_TRUE(header.ok()) << file;
      EXPECT_TRUE(CheckImageIntegrity(bytes, header->format).ok()) << file;
      absl::StatusOr<cv::Mat> decoded = DecodeFrame(bytes, header->width_px, header->height_px);
      ASSERT_TRUE(decoded.ok()) << file << ": " << decoded.status();
      const cv::Mat read = cv::imread(file, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
      EXPECT_EQ(cv::norm(*decoded, read, cv::NORM_INF), 0.0) << file;
      ++checked;
    }
  }
  EXPECT_GE(checked, 70);
}

// A sink that counts the updates made ready.
class CountingSink final : public StreamSink {
 public:
  void OnUpdateReady() override {
    std::lock_guard<std::mutex> lock(mu_);
    ++ready_;
    cv_.notify_all();
  }
  void OnSessionClosed(const absl::Status&) override {}
  bool WaitFor(int count) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, std::chrono::seconds(30), [&] { return ready_ >= count; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  int ready_ = 0;
};

// A resume that takes over while the old stream is writing update 0, and says it has update 0:
// update 0 is not sent again (its write reached the client before the server knew).
TEST(SessionTest, TakeoverResumeSkipsTheUpdatesTheClientHas) {
  WorkerPool pool(1);
  const v1::SessionConfig config = TestConfig();
  absl::StatusOr<Camera> camera = convert::FromProto(config.camera());
  ASSERT_TRUE(camera.ok());
  absl::StatusOr<std::unique_ptr<Reconstructor>> rec =
      testing::MakeFakeReconstructor("fake", *camera, LightCalibration{}, PipelineOptions{});
  ASSERT_TRUE(rec.ok());
  auto session = std::make_shared<Session>("s", "owner", config, *std::move(rec), &pool,
                                           absl::Now(), /*resume_window=*/8);
  auto old_sink = std::make_shared<CountingSink>();
  ASSERT_TRUE(session->Attach(old_sink, old_sink.get(), false).ok());
  for (int i = 0; i < 2; ++i) ASSERT_TRUE(session->AcceptFrame(MakeFrame(0, i), old_sink.get()).ok());
  ASSERT_TRUE(old_sink->WaitFor(2));
  std::optional<v1::StreamResponse> writing = session->TakeUpdate(old_sink.get());
  ASSERT_TRUE(writing.has_value());
  ASSERT_EQ(writing->update().index(), 0);
  auto new_sink = std::make_shared<CountingSink>();
  ASSERT_TRUE(session->Attach(new_sink, new_sink.get(), /*take_over=*/true).ok());
  session->Resend(0);
  std::optional<v1::StreamResponse> next = session->TakeUpdate(new_sink.get());
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->update().index(), 1);
  session->Delivered(new_sink.get());
  EXPECT_EQ(session->undelivered(), 0);
  session->Close(absl::AbortedError("test over"));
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
  config.malloc_arenas = 257;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("malloc_arenas"));
  config.malloc_arenas = 0;  // one per worker
  EXPECT_TRUE(config.Validate().ok());
  config.warm_up_frames = 101;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("warm_up_frames"));
  config.warm_up_frames = -1;
  EXPECT_THAT(std::string(config.Validate().message()), HasSubstr("warm_up_frames"));
  config.warm_up_frames = 0;  // none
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
  for (int f = 0; f <= static_cast<int>(MotionFailure::kRegistrationDisagrees); ++f) {
    const auto failure = static_cast<MotionFailure>(f);
    EXPECT_EQ(convert::MotionFailureFromProto(convert::ToProto(failure)), failure) << MotionFailureName(failure);
  }
  for (int s = 0; s <= static_cast<int>(MotionSource::kEpipolarRegistrationLength); ++s) {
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
