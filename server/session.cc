#include "server/session.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <exception>
#include <string>
#include <utility>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "proto/convert/convert.h"
#include "server/image_header.h"
#include "server/image_integrity.h"

namespace haustra::server {

absl::StatusOr<cv::Mat> DecodeFrame(const std::string& bytes, int expected_width_px,
                                    int expected_height_px) {
  absl::StatusOr<ImageHeader> header = ReadImageHeader(bytes);
  if (!header.ok()) return header.status();
  if (header->width_px != expected_width_px || header->height_px != expected_height_px) {
    return absl::InvalidArgumentError(absl::StrCat(
        "image is ", header->width_px, " x ", header->height_px, " px but the camera is ",
        expected_width_px, " x ", expected_height_px));
  }
  if (absl::Status s = CheckImageIntegrity(bytes, header->format); !s.ok()) return s;
  cv::Mat image;
  try {
    cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
    image = cv::imdecode(raw, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("image bytes do not decode: ", e.what()));
  }
  if (image.empty()) return absl::InvalidArgumentError("image bytes do not decode");
  if (image.depth() != CV_8U) {
    return absl::InvalidArgumentError("frames must be 8-bit images");
  }
  if (image.channels() == 4) {
    cv::cvtColor(image, image, cv::COLOR_BGRA2BGR);
  } else if (image.channels() != 1 && image.channels() != 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("frames must be gray or BGR, this one has ", image.channels(), " channels"));
  }
  if (image.cols != expected_width_px || image.rows != expected_height_px) {
    return absl::InvalidArgumentError(absl::StrCat("decoded image is ", image.cols, " x ",
                                                   image.rows, " px, not the header's size"));
  }
  return image;
}

Session::Session(std::string id, std::string owner, v1::SessionConfig config,
                 std::unique_ptr<Reconstructor> reconstructor, WorkerPool* pool, absl::Time now,
                 int resume_window, LoadMeter* meter, std::shared_ptr<SessionLoad> load)
    : id_(std::move(id)),
      owner_(std::move(owner)),
      config_(std::move(config)),
      created_(now),
      reconstructor_(std::move(reconstructor)),
      queue_(std::make_shared<SerialQueue>(pool)),
      idle_since_(now),
      resume_window_(static_cast<size_t>(std::max(0, resume_window))),
      meter_(meter),
      load_(std::move(load)) {}

absl::Status Session::Attach(std::weak_ptr<StreamSink> sink, const StreamSink* raw,
                             bool take_over) {
  std::shared_ptr<StreamSink> previous;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return absl::NotFoundError(absl::StrCat("session ", id_, " is closed"));
    if (sink_raw_ != nullptr) {
      if (!take_over) {
        return absl::FailedPreconditionError(
            absl::StrCat("session ", id_, " already has a live stream"));
      }
      previous = sink_.lock();
    }
    sink_ = std::move(sink);
    sink_raw_ = raw;
    front_out_ = false;  // the previous stream's write in flight, if any, is the new one's now
  }
  if (previous) {
    previous->OnSessionClosed(absl::AbortedError(absl::StrCat(
        "session ", id_, " was taken over by a newer stream (a resume by its owner)")));
  }
  return absl::OkStatus();
}

void Session::Detach(const StreamSink* raw, absl::Time now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (sink_raw_ != raw) return;
  sink_.reset();
  sink_raw_ = nullptr;
  front_out_ = false;
  idle_since_ = now;
}

absl::Status Session::AcceptFrame(v1::Frame frame, const StreamSink* raw) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return absl::AbortedError(absl::StrCat("session ", id_, " is closed"));
    if (raw != sink_raw_) {
      return absl::AbortedError(
          absl::StrCat("session ", id_, " was taken over by a newer stream"));
    }
    if (frame.index() < next_index_) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame.index is ", frame.index(), " but session ", id_, " expects an index >= ",
          next_index_, " (indices must increase)"));
    }
    if (frame.index() == std::numeric_limits<int64_t>::max()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame.index is ", frame.index(), "; the largest index a session takes is ",
          std::numeric_limits<int64_t>::max() - 1));
    }
    if (!std::isfinite(frame.timestamp_s())) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", frame.index(),
                                                     ": frame.timestamp_s is not finite"));
    }
    next_index_ = frame.index() + 1;
    ++accepted_;
  }
  const absl::Time accepted_at = absl::Now();  // real time, as the worker time
  if (load_) load_->FrameAccepted(accepted_at);
  queue_->Post([self = shared_from_this(), frame = std::move(frame), accepted_at] {
    self->Process(frame, accepted_at);
  });
  return absl::OkStatus();
}

int64_t Session::next_frame_index() const {
  std::lock_guard<std::mutex> lock(mu_);
  return next_index_;
}

int64_t Session::undelivered() const {
  std::lock_guard<std::mutex> lock(mu_);
  return accepted_ - delivered_;
}

int64_t Session::unwritten() const {
  std::lock_guard<std::mutex> lock(mu_);
  return accepted_ - delivered_ - (front_out_ ? 1 : 0);
}

void Session::Process(const v1::Frame& frame, absl::Time accepted_at) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return;
  }
  const absl::Time start = absl::Now();
  v1::StreamResponse response;
  bool failed = false;
  const absl::Time decode_start = absl::Now();
  absl::StatusOr<cv::Mat> image = DecodeFrame(frame.image(), camera_width_px(), camera_height_px());
  const double decode_ms = absl::ToDoubleMilliseconds(absl::Now() - decode_start);
  if (!image.ok()) {
    *response.mutable_update() = convert::ErrorUpdate(
        frame.index(), frame.timestamp_s(),
        absl::Status(image.status().code(),
                     absl::StrCat("frame ", frame.index(), ": ", image.status().message())));
    failed = true;
  } else {
    FrameInput input;
    input.image = *std::move(image);
    input.index = frame.index();
    input.timestamp_s = frame.timestamp_s();
    absl::StatusOr<FrameResult> result;
    try {
      result = reconstructor_->ProcessFrame(input);
    } catch (const std::exception& e) {
      result = absl::InternalError(absl::StrCat("the pipeline raised an exception: ", e.what()));
    }
    if (result.ok()) {
      result->timings.insert(result->timings.begin(), StageTiming{"decode", decode_ms});
      *response.mutable_update() = convert::ToProto(*result);
    } else {
      *response.mutable_update() = convert::ErrorUpdate(
          frame.index(), frame.timestamp_s(),
          absl::Status(result.status().code(),
                       absl::StrCat("frame ", frame.index(), ": ", result.status().message())));
      failed = true;
    }
  }
  const absl::Time end = absl::Now();
  if (load_) load_->FrameProcessed(end - start);
  if (meter_) {
    meter_->FrameDone(static_cast<int64_t>(camera_width_px()) * camera_height_px(), end - start,
                      end - accepted_at, end);
  }
  std::shared_ptr<StreamSink> sink;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return;
    ++processed_;
    if (failed) ++failed_;
    outbox_.push_back(std::move(response));
    sink = sink_.lock();
  }
  if (sink) sink->OnUpdateReady();
}

std::optional<v1::StreamResponse> Session::TakeUpdate(const StreamSink* raw) {
  std::lock_guard<std::mutex> lock(mu_);
  if (raw != sink_raw_ || front_out_ || outbox_.empty()) return std::nullopt;
  front_out_ = true;
  return outbox_.front();
}

void Session::Delivered(const StreamSink* raw) {
  std::lock_guard<std::mutex> lock(mu_);
  if (raw != sink_raw_ || !front_out_) return;
  front_out_ = false;
  ++delivered_;
  v1::StreamResponse update = std::move(outbox_.front());
  outbox_.pop_front();
  if (resume_window_ == 0) return;
  written_.push_back(std::move(update));
  while (written_.size() > resume_window_) written_.pop_front();
}

void Session::Resend(int64_t last_received_index) {
  std::lock_guard<std::mutex> lock(mu_);
  while (!written_.empty() && written_.back().update().index() > last_received_index) {
    outbox_.push_front(std::move(written_.back()));
    written_.pop_back();
    --delivered_;
  }
  // The client has these (an old stream's write completed on the wire before it knew).
  while (!front_out_ && !outbox_.empty() && outbox_.front().update().index() <= last_received_index) {
    ++delivered_;
    if (resume_window_ > 0) {
      written_.push_back(std::move(outbox_.front()));
      while (written_.size() > resume_window_) written_.pop_front();
    }
    outbox_.pop_front();
  }
}

void Session::ReturnUpdate(const StreamSink* raw) {
  std::lock_guard<std::mutex> lock(mu_);
  if (raw == sink_raw_) front_out_ = false;
}

void Session::PostModel(
    int64_t max_trajectory_points,
    std::function<void(const ReconstructionModel& model, int64_t next_index)> task) {
  queue_->Post([self = shared_from_this(), max_trajectory_points, task = std::move(task)] {
    ReconstructionModel model;
    bool closed;
    int64_t next_index;
    {
      std::lock_guard<std::mutex> lock(self->mu_);
      closed = self->closed_;
      next_index = self->next_index_;
    }
    if (!closed) model = self->reconstructor_->Model(max_trajectory_points);
    task(model, next_index);
  });
}

void Session::Close(const absl::Status& reason) {
  std::shared_ptr<StreamSink> sink;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_) return;
    closed_ = true;
    outbox_.clear();
    front_out_ = false;
    sink = sink_.lock();
  }
  if (sink) sink->OnSessionClosed(reason);
}

bool Session::closed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return closed_;
}

v1::SessionInfo Session::Info(absl::Time now) const {
  v1::SessionInfo info;
  info.set_session_id(id_);
  *info.mutable_config() = config_;
  info.set_owner(owner_);
  info.set_created_unix_ms(absl::ToUnixMillis(created_));
  std::lock_guard<std::mutex> lock(mu_);
  info.set_state(closed_ ? v1::SessionInfo::STATE_CLOSED
                 : sink_raw_ != nullptr ? v1::SessionInfo::STATE_STREAMING
                                        : v1::SessionInfo::STATE_IDLE);
  info.set_next_frame_index(next_index_);
  info.set_frames_accepted(accepted_);
  info.set_frames_processed(processed_);
  info.set_frames_failed(failed_);
  info.set_idle_s(sink_raw_ != nullptr || closed_ ? 0.0
                                                  : absl::ToDoubleSeconds(now - idle_since_));
  return info;
}

bool Session::IdleLongerThan(absl::Time now, absl::Duration idle) const {
  std::lock_guard<std::mutex> lock(mu_);
  return !closed_ && sink_raw_ == nullptr && now - idle_since_ > idle;
}

}  // namespace haustra::server
