"""Haustra Python SDK: a thin client over the generated haustra.v1 stubs.

The stubs (haustra/v1/haustra_pb2*.py) are generated at build time into <build>/python; put
that folder and this one on sys.path (or PYTHONPATH). Everything the protocol means is
documented in proto/haustra/v1/haustra.proto.

    from haustra_client import Client, read_sequence
    seq = read_sequence("phantom/")
    with Client("127.0.0.1:50051") as client:
        for update in client.stream(seq.session_config(), seq.frames()):
            print(update.index, update.status)
"""
import csv
import os
import re
import threading
import time
import uuid

import grpc

import haustra_security
from haustra.v1 import haustra_pb2 as pb
from haustra.v1 import haustra_pb2_grpc as pb_grpc

SESSION_ID_KEY = "haustra-session-id"

# Keepalive during calls: a server that vanished without closing the connection is noticed
# within 15 s and the stream fails UNAVAILABLE, ready for a resume (the server accepts pings
# every 5 s at most often; haustra.proto, Sessions).
KEEPALIVE_OPTIONS = [("grpc.keepalive_time_ms", 10000), ("grpc.keepalive_timeout_ms", 5000),
                     ("grpc.http2.max_pings_without_data", 0)]


def _matrix(text, key):
    """Reads `key: !!opencv-matrix ... data: [...]` from an OpenCV FileStorage YAML text."""
    m = re.search(key + r":\s*!!opencv-matrix(.*?)data:\s*\[([^\]]*)\]", text, re.S)
    if not m:
        return None
    return [float(v) for v in m.group(2).replace("\n", " ").split(",") if v.strip()]


def _scalar(text, key):
    m = re.search(r"^" + key + r":\s*\"?([^\"\n#]+)\"?", text, re.M)
    return m.group(1).strip() if m else None


def read_camera_yaml(path):
    """camera.yaml of the sequence format -> haustra.v1.Camera (mask PNG included)."""
    with open(path) as f:
        text = f.read()
    model = (_scalar(text, "model") or "pinhole").lower()
    camera = pb.Camera(
        model=pb.Camera.MODEL_PINHOLE if model == "pinhole" else pb.Camera.MODEL_KANNALA_BRANDT,
        width_px=int(_scalar(text, "image_width")),
        height_px=int(_scalar(text, "image_height")))
    k = _matrix(text, "K")
    camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px = k[0], k[4], k[2], k[5]
    d = _matrix(text, "D")
    if d and model != "equidistant":
        camera.distortion.extend(d)
    elif model == "equidistant":
        camera.distortion.extend([0.0, 0.0, 0.0, 0.0])
    fov = _scalar(text, "fov_deg")
    if fov:
        camera.fov_deg = float(fov)
    mask = _scalar(text, "mask")
    if mask:
        with open(os.path.join(os.path.dirname(path), mask), "rb") as f:
            camera.mask_png = f.read()
    return camera


class Sequence:
    """A sequence folder (camera.yaml, frames/, optional frames.csv and sequence.yaml)."""

    def __init__(self, folder):
        self.folder = folder
        self.camera = read_camera_yaml(os.path.join(folder, "camera.yaml"))
        fps = 5.0
        seq_yaml = os.path.join(folder, "sequence.yaml")
        if os.path.exists(seq_yaml):
            with open(seq_yaml) as f:
                value = _scalar(f.read(), "fps")
                fps = float(value) if value else fps
        csv_path = os.path.join(folder, "frames.csv")
        if os.path.exists(csv_path):
            with open(csv_path) as f:
                rows = [r for r in csv.DictReader(f)]
            self.entries = [(int(r["index"]), float(r["timestamp_s"]), r["file"]) for r in rows]
        else:
            names = sorted(n for n in os.listdir(os.path.join(folder, "frames"))
                           if n.lower().endswith((".png", ".jpg", ".jpeg")))
            self.entries = [(i, i / fps, "frames/" + n) for i, n in enumerate(names)]

    def session_config(self, pipeline="", label=""):
        return pb.SessionConfig(camera=self.camera, pipeline=pipeline, label=label)

    def frames(self, start=0):
        """haustra.v1.Frame messages with the image bytes exactly as stored."""
        for index, timestamp_s, name in self.entries[start:]:
            with open(os.path.join(self.folder, name), "rb") as f:
                yield pb.Frame(image=f.read(), index=index, timestamp_s=timestamp_s)


def read_sequence(folder):
    return Sequence(folder)


class _Window:
    """The frames a stream may have without an update read: take() before each frame (blocks
    until the size is known and while the window is full; False once the stream ended), read()
    per update taken, open(n) with the server's SessionOpened.max_frames_in_flight (0 = none),
    unless the caller fixed the size (not None)."""

    def __init__(self, size):
        self._size = size
        self._fixed = size is not None
        self._sent = 0
        self._read = 0
        self._ended = False
        self._cond = threading.Condition()

    def open(self, server_size):
        with self._cond:
            if not self._fixed:
                self._size = server_size
            self._cond.notify_all()

    def take(self):
        with self._cond:
            while not self._ended and (self._size is None or (
                    self._size > 0 and self._sent - self._read >= self._size)):
                self._cond.wait(0.5)
            if self._ended:
                return False
            self._sent += 1
            return True

    def read(self):
        with self._cond:
            self._read += 1
            self._cond.notify_all()

    def end(self):
        with self._cond:
            self._ended = True
            self._cond.notify_all()


class StreamResult:
    """What Client.stream_with_recovery got: `updates` (frame index -> the last FrameUpdate
    received for it), `missing` (indices of frames taken from the source that have no update),
    `sessions` ([(session_id, first frame index sent to it)], more than one after a session was
    lost and reopened), `reconnects`, and `error` (the grpc.RpcError that ended the stream, or
    None when every frame was sent and answered)."""

    def __init__(self):
        self.updates = {}
        self.missing = []
        self.sessions = []
        self.reconnects = 0
        self.error = None

    @property
    def ok(self):
        return self.error is None


class Client:
    """A channel to a Haustra server. Plain text is for loopback only: pass
    security=haustra_security.SecurityOptions(tls_ca=..., tls_cert=..., tls_key=..., token=...)
    (the CLI's --tls-* / --token options and HAUSTRA_* fallbacks), or grpc credentials, for
    anything else. A token is never sent in plain text to a non-loopback target (ValueError)."""

    def __init__(self, target, credentials=None, token=None, security=None):
        options = [("grpc.max_receive_message_length", -1)] + KEEPALIVE_OPTIONS
        self._auth = []
        if security is not None:
            self.channel = haustra_security.secure_channel(target, security, options)
        elif credentials is not None:
            self.channel = grpc.secure_channel(target, credentials, options=options)
        else:
            if token and not haustra_security.is_loopback_target(target):
                raise ValueError("refusing to send a bearer token in plain text to '%s'" % target)
            self.channel = grpc.insecure_channel(target, options=options)
        if token and security is None:
            self._auth = [("authorization", "Bearer " + token)]
        self.stub = pb_grpc.ReconstructionStub(self.channel)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.channel.close()

    def _metadata(self, session_id=None):
        md = list(self._auth)
        if session_id:
            md.append((SESSION_ID_KEY, session_id))
        return md

    def stream(self, config, frames, session_id=None, resume=False, last_received_index=None,
               max_in_flight=None):
        """Opens (or resumes) a session and streams `frames` (haustra.v1.Frame); yields one
        FrameUpdate per frame, in order. The session id is in self.last_session_id. A resume
        with last_received_index gets the updates after it, and none up to it. A frame is sent
        only while fewer than max_in_flight frames lack an update this generator has yielded
        (default: the server's SessionOpened.max_frames_in_flight; 0 = no window), so that a
        caller who stops taking updates stops the server's work for it too."""
        session_id = session_id or str(uuid.uuid4())
        self.last_session_id = session_id
        window = _Window(max_in_flight)

        def requests():
            if resume:
                resume_request = pb.ResumeSession()
                if last_received_index is not None:
                    resume_request.last_received_index = last_received_index
                yield pb.StreamRequest(resume=resume_request)
            else:
                yield pb.StreamRequest(open=pb.OpenSession(config=config))
            for frame in frames:
                if not window.take():
                    return
                yield pb.StreamRequest(frame=frame)

        call = self.stub.Stream(requests(), metadata=self._metadata(session_id))
        try:
            for response in call:
                if response.HasField("opened"):
                    self.last_opened = response.opened
                    window.open(response.opened.max_frames_in_flight)
                    continue
                window.read()
                yield response.update
        finally:
            window.end()
            call.cancel()  # a caller that left early ends the stream (no-op once it finished)

    def stream_with_recovery(self, config, frames, session_id=None, max_reconnects=5,
                             reopen_lost_session=True, backoff_s=0.5, on_update=None,
                             on_event=None):
        """Streams `frames` (haustra.v1.Frame, any iterable) through a session and survives
        what a hospital network does, as `haustra replay` does: a stream that fails UNAVAILABLE
        (connection lost, server draining) is resumed with the last update received and the
        frames without an update are sent again; when the resume finds the session gone
        (NOT_FOUND: the server restarted) a new session is opened for the remaining frames
        (unless reopen_lost_session is False); a server at capacity (RESOURCE_EXHAUSTED "at
        capacity", before the session opened) is asked again under a new session id, which a
        balancer sends to another replica. At most max_reconnects such steps, backoff_s
        doubling up to 8 s between them. Never raises for a failed stream: returns a
        StreamResult with every update received (also when it failed), the frames that have
        none, the sessions used and the error, if any. on_update(update) is called once per
        frame index; on_event(text) for each resume or new session."""
        result = StreamResult()
        session_id = session_id or str(uuid.uuid4())
        result.sessions.append((session_id, 0))
        lock = threading.Lock()
        source = iter(frames)
        unacknowledged = {}  # index -> Frame, sent or taken, no update yet
        state = {"exists": False, "last": None}
        attempt = 0
        while True:
            opened = threading.Event()
            call_state = {"next": None, "ended": False}
            resuming = state["exists"]
            window = _Window(None)

            def requests(resuming=resuming, opened=opened, call_state=call_state, window=window):
                if resuming:
                    resume = pb.ResumeSession()
                    if state["last"] is not None:
                        resume.last_received_index = state["last"]
                    yield pb.StreamRequest(resume=resume)
                else:
                    yield pb.StreamRequest(open=pb.OpenSession(config=config))
                opened.wait()  # frames only once the server said which index it expects
                if call_state["ended"]:
                    return
                with lock:
                    resend = [unacknowledged[i] for i in sorted(unacknowledged)
                              if i >= call_state["next"]]
                for frame in resend:
                    if not window.take():
                        return
                    yield pb.StreamRequest(frame=frame)
                while window.take():
                    frame = next(source, None)
                    if frame is None:
                        return
                    with lock:
                        unacknowledged[frame.index] = frame
                    yield pb.StreamRequest(frame=frame)

            error = None
            try:
                for response in self.stub.Stream(requests(),
                                                 metadata=self._metadata(session_id)):
                    if response.HasField("opened"):
                        call_state["next"] = response.opened.next_frame_index
                        state["exists"] = True
                        window.open(response.opened.max_frames_in_flight)
                        opened.set()
                        continue
                    update = response.update
                    with lock:
                        unacknowledged.pop(update.index, None)
                    first = update.index not in result.updates
                    result.updates[update.index] = update  # a resend replaces: keep the last
                    state["last"] = max(update.index, state["last"] if state["last"] is not None
                                        else update.index)
                    if first and on_update:
                        on_update(update)
                    window.read()
            except grpc.RpcError as e:
                error = e
            finally:
                call_state["ended"] = True
                window.end()
                opened.set()
            result.error = error
            if error is None or attempt >= max_reconnects:
                break
            code = error.code()
            if (not state["exists"] and code == grpc.StatusCode.RESOURCE_EXHAUSTED
                    and "at capacity" in (error.details() or "")):
                # Refused by admission control before it opened: the same frames under a new
                # id (a balancer hashing on the id sends it to another replica).
                session_id = str(uuid.uuid4())
                result.sessions[-1] = (session_id, result.sessions[-1][1])
                if on_event:
                    on_event("%s; opening session %s instead" % (error.details(), session_id))
            elif resuming and code == grpc.StatusCode.NOT_FOUND:
                if not reopen_lost_session:
                    break
                lost = session_id
                session_id = str(uuid.uuid4())
                state["exists"] = False
                with lock:
                    first_index = min(unacknowledged) if unacknowledged else None
                result.sessions.append((session_id, first_index))
                if on_event:
                    on_event("session %s is gone from the server; opened session %s" %
                             (lost, session_id))
            elif code == grpc.StatusCode.UNAVAILABLE or (
                    attempt > 0 and code in (grpc.StatusCode.FAILED_PRECONDITION,
                                             grpc.StatusCode.ALREADY_EXISTS)):
                if code == grpc.StatusCode.ALREADY_EXISTS:
                    state["exists"] = True  # an earlier open reached the server
                if on_event:
                    on_event("stream ended with %s; resuming session %s" % (code.name, session_id))
            else:
                break
            attempt += 1
            result.reconnects += 1
            time.sleep(backoff_s)
            backoff_s = min(2 * backoff_s, 8.0)
        result.missing = sorted(unacknowledged)
        self.last_session_id = session_id
        return result

    def server_info(self):
        return self.stub.GetServerInfo(pb.GetServerInfoRequest(), metadata=self._metadata())

    def get_session(self, session_id):
        return self.stub.GetSession(pb.GetSessionRequest(), metadata=self._metadata(session_id))

    def list_sessions(self):
        return self.stub.ListSessions(pb.ListSessionsRequest(), metadata=self._metadata()).sessions

    def close_session(self, session_id):
        return self.stub.CloseSession(pb.CloseSessionRequest(),
                                      metadata=self._metadata(session_id)).session

    def model(self, session_id):
        """The accumulated model: (header, folds, trajectory) from all chunks."""
        header, folds, trajectory = None, [], []
        for chunk in self.stub.GetModel(pb.GetModelRequest(), metadata=self._metadata(session_id)):
            if chunk.HasField("header"):
                header = chunk.header
            folds.extend(chunk.folds)
            trajectory.extend(chunk.trajectory)
        return header, folds, trajectory
