#include "server/stream_reactor.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "server/image_header.h"
#include "server/service.h"

namespace haustra::server {

void StreamReactor::Start() {
  self_ = shared_from_this();
  started_ = service_->deps_.clock();
  service_->AddLive(this, self_);
  absl::StatusOr<std::string> identity = service_->deps_.identify(*context_);
  bool start_read = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!identity.ok()) {
      finish_status_ = identity.status();
    } else if (service_->draining_) {
      finish_status_ = DrainingStatus();
    } else {
      identity_ = *identity;
      reading_ = start_read = true;
    }
  }
  if (start_read) {
    StartRead(&request_);
  } else {
    Pump();
  }
}

void StreamReactor::OnReadDone(bool ok) {
  if (!ok) {
    std::lock_guard<std::mutex> lock(mu_);
    reading_ = false;
    reads_done_ = true;
    if (context_->IsCancelled()) cancelled_ = true;
    if (!session_ && !finish_status_) {
      finish_status_ = absl::InvalidArgumentError(
          "the stream ended before its first request: send `open` or `resume` first");
    }
  } else {
    absl::Status status = HandleRequest();
    std::lock_guard<std::mutex> lock(mu_);
    reading_ = false;
    if (!status.ok() && !finish_status_ && !request_error_) {
      if (session_) {
        request_error_ = status;  // the accepted frames' updates go out first
      } else {
        finish_status_ = status;
      }
    }
  }
  Pump();
}

void StreamReactor::OnWriteDone(bool ok) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    if (current_is_update_) {
      if (ok) {
        session_->Delivered(this);
      } else {
        session_->ReturnUpdate(this);
      }
    }
    if (!ok) cancelled_ = true;
  }
  Pump();
}

void StreamReactor::OnCancel() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    cancelled_ = true;
  }
  Pump();
}

void StreamReactor::OnDone() {
  std::shared_ptr<Session> session;
  grpc::Status status;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session = session_;
    status = final_status_;
  }
  if (session) {
    session->Detach(this, service_->deps_.clock());
    service_->deps_.logger->info(
        "event=stream_done session={} identity={} code={} next_frame_index={}", session->id(),
        identity_, static_cast<int>(status.error_code()), session->next_frame_index());
  } else {
    service_->deps_.logger->info("event=stream_done session=none identity={} code={} error=\"{}\"",
                                 identity_, static_cast<int>(status.error_code()),
                                 status.error_message());
  }
  service_->RemoveLive(this);
  if (session && service_->deps_.on_stream_done) service_->deps_.on_stream_done(session->id());
  std::shared_ptr<StreamReactor> self = std::move(self_);  // may free this on return
}

void StreamReactor::OnSessionClosed(const absl::Status& status) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!finish_status_) finish_status_ = status;
  }
  Pump();
}

bool StreamReactor::TimeOutIfUnopened(absl::Time now, absl::Duration limit) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (session_ || finish_status_ || finished_ || now - started_ <= limit) return false;
    finish_status_ = absl::DeadlineExceededError(absl::StrCat(
        "no first request (`open` or `resume`) within ", absl::FormatDuration(limit),
        " of the stream's start"));
  }
  Pump();
  return true;
}

void StreamReactor::Drain() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    draining_ = true;
  }
  Pump();
}

absl::Status StreamReactor::HandleRequest() {
  std::shared_ptr<Session> session;
  bool draining;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session = session_;
    draining = draining_;
  }
  if (!session) return HandleFirst();
  switch (request_.kind_case()) {
    case v1::StreamRequest::kFrame: break;
    case v1::StreamRequest::kOpen:
    case v1::StreamRequest::kResume:
      return absl::InvalidArgumentError(
          "`open` / `resume` may only be the first request of a stream; later requests carry "
          "frames");
    default:
      return absl::InvalidArgumentError("a request with no frame set");
  }
  if (draining) return absl::OkStatus();  // not accepted: next_frame_index tells the client
  const v1::Frame& frame = request_.frame();
  absl::StatusOr<ImageHeader> header = ReadImageHeader(frame.image());
  const Limits& limits = service_->limits_;
  if (header.ok() && (header->width_px > limits.max_image_width_px ||
                      header->height_px > limits.max_image_height_px)) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "frame ", frame.index(), ": image of ", header->width_px, " x ", header->height_px,
        " px exceeds this server's limit of ", limits.max_image_width_px, " x ",
        limits.max_image_height_px, " px (see GetServerInfo)"));
  }
  return session->AcceptFrame(std::move(*request_.mutable_frame()), this);
}

absl::Status StreamReactor::HandleFirst() {
  switch (request_.kind_case()) {
    case v1::StreamRequest::kOpen:
      return OpenNewSession();
    case v1::StreamRequest::kResume:
      return ResumeSession();
    default:
      return absl::InvalidArgumentError(
          "the first request of a stream must be `open` (a new session) or `resume` (session "
          "id in metadata \"haustra-session-id\")");
  }
}

absl::Status StreamReactor::OpenNewSession() {
  absl::StatusOr<std::shared_ptr<Session>> opened =
      service_->OpenSession(*context_, identity_, request_.open().config());
  if (!opened.ok()) return opened.status();
  std::shared_ptr<Session> session = *std::move(opened);
  if (absl::Status s = session->Attach(weak_from_this(), this, /*take_over=*/false); !s.ok()) {
    service_->registry_.Remove(session->id(), identity_).IgnoreError();
    return s;
  }
  QueueOpened(std::move(session), /*resumed=*/false);
  return absl::OkStatus();
}

absl::Status StreamReactor::ResumeSession() {
  if (service_->draining_) return DrainingStatus();
  absl::StatusOr<std::shared_ptr<Session>> found = service_->FindSession(*context_, identity_);
  if (!found.ok()) return found.status();
  std::shared_ptr<Session> session = *std::move(found);
  // Attached first, taking the session over from a stream the server still believes live (a
  // dropped connection not noticed yet; that stream ends ABORTED), so that only the attached
  // stream makes the session resend.
  if (absl::Status s = session->Attach(weak_from_this(), this, /*take_over=*/true); !s.ok()) {
    return s;
  }
  if (request_.resume().has_last_received_index()) {
    session->Resend(request_.resume().last_received_index());
  }
  QueueOpened(std::move(session), /*resumed=*/true);
  return absl::OkStatus();
}

void StreamReactor::QueueOpened(std::shared_ptr<Session> session, bool resumed) {
  v1::StreamResponse opened;
  v1::SessionOpened* o = opened.mutable_opened();
  o->set_session_id(session->id());
  o->set_next_frame_index(session->next_frame_index());
  o->set_resumed(resumed);
  o->set_max_frames_in_flight(service_->limits_.max_frames_in_flight);
  *o->mutable_session() = session->Info(service_->deps_.clock());
  context_->AddInitialMetadata(kSessionIdMetadataKey, session->id());
  service_->deps_.logger->info("event={} session={} identity={} next_frame_index={}",
                               resumed ? "stream_resumed" : "stream_opened", session->id(),
                               identity_, o->next_frame_index());
  std::lock_guard<std::mutex> lock(mu_);
  session_ = std::move(session);
  pending_opened_ = std::move(opened);
}

void StreamReactor::Pump() {
  bool do_write = false, do_read = false;
  std::optional<grpc::Status> do_finish;
  std::shared_ptr<Session> detach;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (finished_) return;
    do_write = TakeNextWriteLocked();
    if (ShouldReadLocked()) reading_ = do_read = true;
    if (!write_in_flight_) do_finish = FinishStatusLocked();
    if (do_finish) {
      finished_ = true;
      final_status_ = *do_finish;
      do_read = false;
      detach = session_;
    }
  }
  if (do_write) StartWrite(&current_);
  if (do_read) StartRead(&request_);
  if (do_finish) {
    // The session is free for a resume before the client can learn that this stream ended
    // (OnDone, which detaches too, may run after the client already has the status).
    if (detach) {
      detach->Detach(this, service_->deps_.clock());
      context_->AddTrailingMetadata(kSessionIdMetadataKey, detach->id());
    }
    Finish(*do_finish);
  }
}

bool StreamReactor::StoppingLocked() const { return finish_status_.has_value() || cancelled_; }

bool StreamReactor::TakeNextWriteLocked() {
  if (write_in_flight_ || StoppingLocked()) return false;
  if (pending_opened_) {
    current_ = std::move(*pending_opened_);
    pending_opened_.reset();
    current_is_update_ = false;
  } else {
    std::optional<v1::StreamResponse> update;
    if (session_) update = session_->TakeUpdate(this);
    if (!update) return false;
    current_ = std::move(*update);
    current_is_update_ = true;
  }
  write_in_flight_ = true;
  return true;
}

bool StreamReactor::ShouldReadLocked() const {
  return session_ && !reading_ && !reads_done_ && !StoppingLocked() && !draining_ &&
         !request_error_ && session_->undelivered() < service_->limits_.max_frames_in_flight;
}

std::optional<grpc::Status> StreamReactor::FinishStatusLocked() const {
  if (finish_status_) return ToGrpcStatus(*finish_status_);
  if (cancelled_) return grpc::Status(grpc::StatusCode::CANCELLED, "the client cancelled the stream");
  if (!session_) {
    if (draining_) return ToGrpcStatus(DrainingStatus());
    return std::nullopt;
  }
  if (pending_opened_ || !(reads_done_ || draining_ || request_error_) ||
      session_->undelivered() != 0) {
    return std::nullopt;
  }
  if (request_error_) return ToGrpcStatus(*request_error_);
  if (reads_done_) return grpc::Status::OK;
  return ToGrpcStatus(absl::UnavailableError(
      absl::StrCat("the server is shutting down; every accepted frame was processed and its "
                   "update sent (next_frame_index ",
                   session_->next_frame_index(), ")")));
}

}  // namespace haustra::server
