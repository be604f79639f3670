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
import uuid

import grpc

import haustra_security
from haustra.v1 import haustra_pb2 as pb
from haustra.v1 import haustra_pb2_grpc as pb_grpc

SESSION_ID_KEY = "haustra-session-id"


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


class Client:
    """A channel to a Haustra server. Plain text is for loopback only: pass
    security=haustra_security.SecurityOptions(tls_ca=..., tls_cert=..., tls_key=..., token=...)
    (the CLI's --tls-* / --token options and HAUSTRA_* fallbacks), or grpc credentials, for
    anything else. A token is never sent in plain text to a non-loopback target (ValueError)."""

    def __init__(self, target, credentials=None, token=None, security=None):
        options = [("grpc.max_receive_message_length", -1)]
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

    def stream(self, config, frames, session_id=None, resume=False):
        """Opens (or resumes) a session and streams `frames` (haustra.v1.Frame); yields one
        FrameUpdate per frame, in order. The session id is in self.last_session_id."""
        session_id = session_id or str(uuid.uuid4())
        self.last_session_id = session_id

        def requests():
            if resume:
                yield pb.StreamRequest(resume=pb.ResumeSession())
            else:
                yield pb.StreamRequest(open=pb.OpenSession(config=config))
            for frame in frames:
                yield pb.StreamRequest(frame=frame)

        for response in self.stub.Stream(requests(), metadata=self._metadata(session_id)):
            if response.HasField("opened"):
                self.last_opened = response.opened
                continue
            yield response.update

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
