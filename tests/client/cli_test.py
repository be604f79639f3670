#!/usr/bin/env python3
"""End-to-end tests of the real binaries on loopback: haustra-server on 127.0.0.1:0, then
  --case sdk     the Python SDK example streams a phantom sequence; RPCs of the SDK
  --case replay  `haustra health`, `haustra replay` vs `haustra eval` on the same sequence
  --case reflection  server reflection (grpc.reflection.v1alpha) lists the services and serves
                 haustra.proto's descriptor, so that grpcurl-like tools work without the .proto
  --case bench    `haustra bench` with 3 sessions on a small phantom: every update arrives, the
                 summary line says so, and a sequence it cannot read is an error
  --case reconnect  `haustra replay` through a TCP relay that cuts every connection once, mid
                 stream: the replay resumes the session and gives the same files as without
  --case keepalive  a connection that goes silent (a relay that stops forwarding, neither side
                 told): the server's keepalive notices within seconds and the session goes idle,
                 and a resume by its owner takes it over at once even before that
  --case restart  kill -9 of the server mid stream and a new server on the same port: `haustra
                 replay` and the SDK's stream_with_recovery open a new session and every frame
                 gets its update; with --no-reopen the replay fails but writes every update it
                 had received and names the frames without one
Each case renders a small phantom with `haustra synth` and stops the server with SIGTERM
(which must exit 0 after draining)."""
import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time


def fail(message):
    print("FAIL: " + message)
    sys.exit(1)


class Server:
    # Unless a case sets them: admission counts the workers' whole time (what else runs beside
    # the test, the other ctest jobs, must not refuse its sessions), and no warm-up (a restarted
    # server listens at once; case_bench checks the warm-up).
    DEFAULTS = {"--admission-other-processes": "false", "--warm-up-frames": "0"}

    def __init__(self, binary, extra=(), listen="127.0.0.1:0"):
        defaults = [x for k, v in self.DEFAULTS.items() if k not in extra for x in (k, v)]
        self.proc = subprocess.Popen([binary, "--listen", listen, *defaults, *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        m = re.search(r"listening on (\S+)", line)
        if not m:
            err = self.proc.stderr.read()
            fail(f"server did not start: {line!r} {err}")
        self.address = m.group(1)

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            fail("server did not stop within 60 s of SIGTERM")
        log = self.proc.stderr.read()
        if rc != 0:
            fail(f"server exited {rc} after SIGTERM:\n{log}")
        if "shutdown_done" not in log:
            fail("server log lacks shutdown_done:\n" + log)
        if "patient-label-secret" in log:
            fail("the server logged a session label")
        return log


def run(cmd, env=None):
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    return out


def synth(haustra, folder, frames):
    out = run([haustra, "synth", "--out", folder, "--frames", str(frames), "--no-depth"])
    if out.returncode != 0:
        fail(f"haustra synth failed: {out.stdout}\n{out.stderr}")


def replay_ok(args, seq, address, out):
    """Replays seq through the server at address into out; the replay must succeed."""
    rp = run([args.haustra, "replay", seq, "--server", address, "--out", out, "--quiet"])
    if rp.returncode != 0:
        fail(f"haustra replay failed:\n{rp.stdout}\n{rp.stderr}")
    return rp


def case_sdk(args, tmp):
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, 6)
    server = Server(args.server)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([args.stubs, args.sdk]))
    example = os.path.join(args.sdk, "examples", "stream_sequence.py")
    out = run([sys.executable, example, seq, "--server", server.address], env=env)
    if out.returncode != 0:
        fail(f"example failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    lines = [l for l in out.stdout.splitlines() if l.startswith("frame ")]
    if [int(l.split()[1].rstrip(":")) for l in lines] != list(range(6)):
        fail("example did not print one update per frame in order:\n" + out.stdout)

    sys.path[:0] = [args.stubs, args.sdk]
    import grpc
    from haustra_client import Client, read_sequence
    with Client(server.address) as client:
        info = client.server_info()
        if info.identity != "anonymous" or "bam" not in info.pipelines:
            fail(f"unexpected server info {info}")
        s = read_sequence(seq)
        updates = list(client.stream(s.session_config(label="patient-label-secret"), s.frames()))
        if [u.index for u in updates] != list(range(6)):
            fail("SDK stream did not return one update per frame")
        # Why each frame got its motion, as enums: the first frame is the world frame, the
        # registered ones say their motion's source.
        from haustra.v1 import haustra_pb2 as pb
        if updates[0].reference_reason != pb.REFERENCE_REASON_FIRST:
            fail(f"frame 0: reference_reason {updates[0].reference_reason}, expected REFERENCE_REASON_FIRST")
        for u in updates:  # a found lumen says how plainly it stands out, in (0, 1]
            if u.lumen.found and not 0.0 < u.lumen.confidence <= 1.0:
                fail(f"frame {u.index}: lumen confidence {u.lumen.confidence} outside (0, 1]")
        for u in updates:  # a pose says how far it can be trusted, in [0, 1]; no pose, 0
            if not 0.0 <= u.pose_confidence <= 1.0 or (not u.has_pose and u.pose_confidence != 0.0):
                fail(f"frame {u.index}: pose confidence {u.pose_confidence} (has_pose {u.has_pose})")
        travel = [u.travel_distance_mm for u in updates]  # the path so far: never shrinks
        if travel[0] != 0.0 or any(b < a for a, b in zip(travel, travel[1:])):
            fail(f"travel_distance_mm {travel} must start at 0 and never decrease")
        if any(abs(u.distance_from_start_mm) > u.travel_distance_mm + 1e-9 for u in updates):
            fail("distance_from_start_mm must lie within the travel so far")
        if updates[0].pose_confidence != 1.0:
            fail(f"frame 0 (the world frame): pose confidence {updates[0].pose_confidence}, expected 1")
        registered = [u for u in updates if u.status == pb.FRAME_STATUS_OK]
        if not registered or any(u.motion_source == pb.MOTION_SOURCE_UNSPECIFIED for u in registered):
            fail("registered frames must carry their motion_source")
        sid = client.last_session_id
        if [x.session_id for x in client.list_sessions()] != [sid]:
            fail("list_sessions should hold exactly the open session")
        if client.get_session(sid).frames_processed != 6:
            fail("get_session: frames_processed != 6")
        header, folds, trajectory = client.model(sid)
        if header is None or header.next_frame_index != 6:
            fail("model header missing or wrong")
        if header.travel_distance_mm != updates[-1].travel_distance_mm:
            fail(f"model travel {header.travel_distance_mm} != the last update's {updates[-1].travel_distance_mm}")
        # A caller that stops taking updates stops the server's work for it: the SDK sends a
        # frame only while fewer than the server's window (SessionOpened.max_frames_in_flight)
        # lack an update taken. Without the window (max_in_flight=0) the transport's buffers let
        # the server go on for a reader that has stopped.
        images = [f.image for f in s.frames()]
        many = [pb.Frame(image=images[i % len(images)], index=i, timestamp_s=0.2 * i)
                for i in range(40)]
        for max_in_flight in [None, 0]:
            updates_gen = client.stream(s.session_config(), iter(many), max_in_flight=max_in_flight)
            next(updates_gen)  # the first update, then the caller stops reading
            time.sleep(2.0)
            window = client.last_opened.max_frames_in_flight
            accepted = client.get_session(client.last_session_id).frames_accepted
            updates_gen.close()
            client.close_session(client.last_session_id)
            if window != 4:
                fail(f"SessionOpened.max_frames_in_flight {window}, expected the server's 4")
            if max_in_flight is None and accepted > 1 + window:
                fail(f"a stopped reader: the server took {accepted} frames, more than 1 + {window}")
            if max_in_flight == 0 and accepted <= 1 + window:
                fail(f"without the window the server took only {accepted} frames: the test shows nothing")
        client.close_session(sid)
        try:
            client.get_session(sid)
            fail("a closed session is still there")
        except grpc.RpcError as e:
            if e.code() != grpc.StatusCode.NOT_FOUND:
                fail(f"closed session: expected NOT_FOUND, got {e.code()}")
    server.stop()


def strip_timings(line):
    obj = json.loads(line)
    obj.pop("timings", None)
    obj.pop("timings_ms", None)
    return obj


def expect_same_outputs(dir_a, dir_b, frames, what):
    """trajectory.tum and folds.json byte for byte, frames.jsonl line for line (timings aside)."""
    for name in ["trajectory.tum", "folds.json"]:
        with open(os.path.join(dir_a, name)) as a, open(os.path.join(dir_b, name)) as b:
            if a.read() != b.read():
                fail(f"{name} differs between {what}")
    with open(os.path.join(dir_a, "frames.jsonl")) as a, \
            open(os.path.join(dir_b, "frames.jsonl")) as b:
        la = [strip_timings(l) for l in a if l.strip()]
        lb = [strip_timings(l) for l in b if l.strip()]
    if la != lb:
        fail(f"frames.jsonl differs between {what} (timings aside)")
    if len(lb) != frames:
        fail(f"frames.jsonl has {len(lb)} lines, expected {frames}")


def case_replay(args, tmp):
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, 12)
    eval_out = os.path.join(tmp, "eval")
    ev = run([args.haustra, "eval", seq, "--out", eval_out])
    if ev.returncode != 0:
        fail(f"haustra eval failed:\n{ev.stdout}\n{ev.stderr}")
    server = Server(args.server)
    health = run([args.haustra, "health", "--server", server.address])
    if health.returncode != 0 or "SERVING" not in health.stdout:
        fail(f"haustra health: {health.returncode} {health.stdout} {health.stderr}")
    replay_out = os.path.join(tmp, "replay")
    replay_ok(args, seq, server.address, replay_out)
    server.stop()
    down = run([args.haustra, "health", "--server", server.address, "--timeout", "1"])
    if down.returncode == 0:
        fail("haustra health exits 0 for a stopped server")
    expect_same_outputs(eval_out, replay_out, 12, "eval and replay")
    for name in ["contours.ply", "folds.ply"]:
        with open(os.path.join(replay_out, name)) as f:
            if not f.readline().startswith("ply"):
                fail(name + " is not a PLY file")
    # Both write the same report (the phantom has ground truth).
    def tables(text):
        i = text.find("\n", text.find("frame status:"))
        return text[i:] if i >= 0 else ""
    if os.path.exists(os.path.join(eval_out, "report.json")):
        with open(os.path.join(eval_out, "report.json")) as a, \
                open(os.path.join(replay_out, "report.json")) as b:
            # The frame times (front_end.timings) are measured, not computed: left out.
            ra, rb = json.load(a), json.load(b)
            for r in (ra, rb):
                r.get("front_end", {}).pop("timings", None)
            if ra != rb:
                fail("report.json differs between eval and replay")


class CuttingRelay:
    """A TCP relay to `target` that closes every open connection once, `cut_after_s` after the
    first one arrived (a dropped network path), and then relays new connections normally.
    Setting `frozen` makes it stop forwarding without closing anything instead: a half-open
    path (a Wi-Fi drop that neither end is told about)."""

    def __init__(self, target, cut_after_s):
        self.frozen = threading.Event()
        host, port = target.rsplit(":", 1)
        self.target = (host, int(port))
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.address = "127.0.0.1:%d" % self.listener.getsockname()[1]
        self.lock = threading.Lock()
        self.open = []
        self.connections = 0
        self.cut = False
        self.cut_after_s = cut_after_s
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.target)
            with self.lock:
                self.connections += 1
                self.open += [client, upstream]
                if self.connections == 1:
                    threading.Timer(self.cut_after_s, self._cut_all).start()
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src, dst):
        try:
            while True:
                data = src.recv(65536)
                if not data or self.frozen.is_set():
                    break
                dst.sendall(data)
        except OSError:
            pass
        if self.frozen.is_set():
            self.frozen.wait()  # silent: never close, never forward
            return
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def _cut_all(self):
        with self.lock:
            self.cut = True
            for s in self.open:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass
            self.open = []

    def close(self):
        self.listener.close()


def case_reconnect(args, tmp):
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, 12)
    server = Server(args.server)
    direct_out = os.path.join(tmp, "direct")
    replay_ok(args, seq, server.address, direct_out)
    # 12 frames at 6 fps take 2 s: the cut at 0.8 s lands in the middle of the stream.
    relay = CuttingRelay(server.address, 0.8)
    cut_out = os.path.join(tmp, "cut")
    rc = run([args.haustra, "replay", seq, "--server", relay.address, "--out", cut_out,
              "--quiet", "--fps", "6"])
    relay.close()
    if rc.returncode != 0:
        fail(f"replay across a cut failed ({rc.returncode}):\n{rc.stdout}\n{rc.stderr}")
    if not relay.cut or relay.connections < 2:
        fail(f"the relay did not cut and see a new connection (cut={relay.cut}, "
             f"connections={relay.connections})")
    if "resuming session" not in rc.stderr:
        fail("replay did not say that it resumed:\n" + rc.stderr)
    no_retry = run([args.haustra, "replay", seq, "--server", CuttingRelay(server.address, 0.8).address,
                    "--quiet", "--fps", "6", "--reconnects", "0"])
    if no_retry.returncode == 0:
        fail("with --reconnects 0 a cut stream must fail")
    server.stop()
    expect_same_outputs(direct_out, cut_out, 12, "the direct replay and the one across the cut")


def case_keepalive(args, tmp):
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, 6)
    server = Server(args.server, extra=["--keepalive-time", "1", "--keepalive-timeout", "1"])
    sys.path[:0] = [args.stubs, args.sdk]
    import grpc
    from haustra.v1 import haustra_pb2 as pb
    from haustra_client import Client, read_sequence
    s = read_sequence(seq)
    frames = list(s.frames())

    def half_open_stream(session_id):
        """Opens `session_id` through a relay, gets 2 updates, then the path goes silent."""
        relay = CuttingRelay(server.address, cut_after_s=1e9)
        hold = threading.Event()

        def requests():
            yield pb.StreamRequest(open=pb.OpenSession(config=s.session_config()))
            for frame in frames[:2]:
                yield pb.StreamRequest(frame=frame)
            hold.wait()

        client = Client(relay.address)
        call = client.stub.Stream(requests(), metadata=[("haustra-session-id", session_id)])
        got = 0
        for response in call:
            got += response.HasField("update")
            if got == 2:
                break
        relay.frozen.set()
        return relay, hold, call, client

    direct = Client(server.address)
    # 1. Nobody resumes: the server notices the silent peer within keepalive time + timeout.
    relay, hold, call, client = half_open_stream("silent-peer")
    start = time.monotonic()
    while direct.get_session("silent-peer").state != pb.SessionInfo.STATE_IDLE:
        if time.monotonic() - start > 10:
            fail("the server did not notice a silent peer within 10 s (keepalive 1 s + 1 s)")
        time.sleep(0.1)
    noticed_s = time.monotonic() - start
    call.cancel()
    hold.set()
    client.close()
    # 2. The owner resumes at once from a new connection: it takes the session over.
    relay, hold, call, client = half_open_stream("takeover")
    start = time.monotonic()
    # It has updates 0 and 1 (the old stream's write of 1 may not have completed on the server
    # yet: without last_received_index it would come again).
    updates = list(direct.stream(None, frames[2:], session_id="takeover", resume=True,
                                 last_received_index=1))
    took_s = time.monotonic() - start
    if [u.index for u in updates] != [2, 3, 4, 5]:
        fail(f"resume after a half-open stream: got updates {[u.index for u in updates]}")
    call.cancel()
    hold.set()
    client.close()
    direct.close()
    print(f"silent peer noticed after {noticed_s:.1f} s; takeover resume took {took_s:.2f} s")
    if took_s > 5:
        fail(f"a resume over a half-open stream took {took_s:.1f} s")
    server.stop()


def jsonl_lines(folder):
    with open(os.path.join(folder, "frames.jsonl")) as f:
        return [strip_timings(l) for l in f if l.strip()]


def wait_processed(args, address, frames, timeout_s=60.0):
    """Blocks until the server's streaming sessions have processed `frames` frames in all (a
    fixed delay is too short on a loaded machine, where the first frames come late)."""
    sys.path[:0] = [args.stubs, args.sdk]
    from haustra_client import Client
    from haustra.v1 import haustra_pb2 as pb
    deadline = time.monotonic() + timeout_s
    with Client(address) as client:
        while time.monotonic() < deadline:
            done = sum(x.frames_processed for x in client.list_sessions()
                       if x.state == pb.SessionInfo.STATE_STREAMING)
            if done >= frames:
                return
            time.sleep(0.02)
    fail(f"the server did not process {frames} frames within {timeout_s} s")


def kill_and_restart(args, server, after_frames):
    """kill -9 of `server` once its streams have processed `after_frames` frames, then a new
    server on the same address."""
    wait_processed(args, server.address, after_frames)
    server.proc.kill()
    server.proc.wait()
    for _ in range(50):  # the port is free again at once (SO_REUSEADDR); retry anyway
        try:
            return Server(args.server, listen=server.address)
        except SystemExit:
            time.sleep(0.1)
    fail("could not restart the server on " + server.address)


def case_restart(args, tmp):
    frames = 16
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, frames)
    server = Server(args.server)
    direct_out = os.path.join(tmp, "direct")
    replay_ok(args, seq, server.address, direct_out)
    direct = jsonl_lines(direct_out)

    # 16 frames at 8 fps take 2 s; the server dies once 4 frames are processed.
    for reopen in (True, False):
        out = os.path.join(tmp, "reopen" if reopen else "no-reopen")
        cmd = [args.haustra, "replay", seq, "--server", server.address, "--out", out, "--quiet",
               "--fps", "8"] + ([] if reopen else ["--no-reopen"])
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        server = kill_and_restart(args, server, 4)
        stdout, stderr = proc.communicate(timeout=300)
        lines = jsonl_lines(out)
        if reopen:
            if proc.returncode != 0:
                fail(f"replay across a restart failed ({proc.returncode}):\n{stdout}\n{stderr}")
            if "opened session" not in stderr:
                fail("replay did not say that it opened a new session:\n" + stderr)
            if sorted(int(l["index"]) for l in lines) != list(range(frames)):
                fail(f"after the restart every frame needs its update: {[l['index'] for l in lines]}")
            first_new = min(i for i, l in enumerate(lines) if l != direct[i]) if lines != direct \
                else frames
            if first_new == 0:
                fail("the updates received before the kill must equal the direct run's")
        else:
            if proc.returncode == 0:
                fail("with --no-reopen a lost session must fail the replay")
            if not lines or lines != direct[:len(lines)]:
                fail(f"--no-reopen: frames.jsonl must keep the {len(lines)} updates received "
                     f"before the kill, equal to the direct run's:\n{stderr}")
            if "have no update" not in stderr and "never sent" not in stderr:
                fail("--no-reopen: the replay must name the frames without an update:\n" + stderr)
            if len(lines) >= frames:
                fail("--no-reopen: the kill came too late to test anything")

    # The SDK does the same.
    sys.path[:0] = [args.stubs, args.sdk]
    from haustra_client import Client, read_sequence
    s = read_sequence(seq)

    def paced(frames_iter, fps):
        start = time.monotonic()
        for i, frame in enumerate(frames_iter):
            time.sleep(max(0.0, start + i / fps - time.monotonic()))
            yield frame

    events = []
    result_box = {}
    with Client(server.address) as client:
        t = threading.Thread(target=lambda: result_box.update(r=client.stream_with_recovery(
            s.session_config(), paced(s.frames(), 8), on_event=events.append)))
        t.start()
        server = kill_and_restart(args, server, 4)
        t.join(timeout=300)
    result = result_box["r"]
    if not result.ok or sorted(result.updates) != list(range(frames)) or result.missing:
        fail(f"SDK across a restart: ok={result.ok} updates={sorted(result.updates)} "
             f"missing={result.missing} events={events} error={result.error}")
    if len(result.sessions) != 2:
        fail(f"SDK across a restart: expected 2 sessions, got {result.sessions} ({events})")
    server.stop()


def case_capacity(args, tmp):
    """Admission control end to end: while session A sends 8 frames/s, a server that admits 0.1
    worker-s/s (2 workers x 0.05) refuses session B "at capacity"; `haustra replay` opens B
    again under a new id after its backoff and, once A is done, B is admitted and loses nothing."""
    frames = 16
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, frames)
    server = Server(args.server, extra=("--workers", "2", "--admission-utilization", "0.05",
                                        "--admission-fps", "1"))
    a_out, b_out = os.path.join(tmp, "a"), os.path.join(tmp, "b")
    a = subprocess.Popen([args.haustra, "replay", seq, "--server", server.address, "--out", a_out,
                          "--quiet", "--fps", "8"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # A's frames are measured: 8 frames/s x >= 12.5 ms each (the pipeline takes 15-40 ms at
    # 320 x 320 on one core) > 0.1 worker-s/s, whatever the machine's speed.
    time.sleep(1.0)
    b = run([args.haustra, "replay", seq, "--server", server.address, "--out", b_out, "--quiet",
             "--reconnects", "20"])
    a_stdout, a_stderr = a.communicate(timeout=120)
    server.stop()
    if a.returncode != 0:
        fail(f"replay A failed:\n{a_stdout}\n{a_stderr}")
    if b.returncode != 0:
        fail(f"replay B failed:\n{b.stdout}\n{b.stderr}")
    if "at capacity" not in b.stderr or "opening session" not in b.stderr:
        fail(f"replay B was not refused at capacity and reopened:\n{b.stderr}")
    expect_same_outputs(a_out, b_out, frames, "the admitted session and the one refused first")


def case_reflection(args, tmp):
    # Stubs for grpc's reflection.proto, generated here with the system protoc (the include path
    # is the proto's own folder, so that no generated `grpc/` package shadows the real one).
    proto_dir = "/usr/share/grpc-proto/grpc/reflection/v1alpha"
    out = run(["protoc", "-I", proto_dir, "--python_out=" + tmp, "--grpc_out=" + tmp,
               "--plugin=protoc-gen-grpc=/usr/bin/grpc_python_plugin",
               os.path.join(proto_dir, "reflection.proto")])
    if out.returncode != 0:
        fail("protoc for reflection.proto failed: " + out.stderr)
    sys.path[:0] = [tmp]
    import grpc
    import reflection_pb2
    import reflection_pb2_grpc
    from google.protobuf import descriptor_pb2
    server = Server(args.server)
    with grpc.insecure_channel(server.address) as channel:
        stub = reflection_pb2_grpc.ServerReflectionStub(channel)
        requests = [reflection_pb2.ServerReflectionRequest(list_services=""),
                    reflection_pb2.ServerReflectionRequest(
                        file_containing_symbol="haustra.v1.Reconstruction"),
                    reflection_pb2.ServerReflectionRequest(file_containing_symbol="no.such.Thing")]
        responses = list(stub.ServerReflectionInfo(iter(requests), timeout=30))
    server.stop()
    if len(responses) != 3:
        fail(f"expected 3 reflection responses, got {len(responses)}")
    services = {s.name for s in responses[0].list_services_response.service}
    for name in ["haustra.v1.Reconstruction", "grpc.health.v1.Health"]:
        if name not in services:
            fail(f"reflection does not list {name}: {sorted(services)}")
    files = [descriptor_pb2.FileDescriptorProto.FromString(b)
             for b in responses[1].file_descriptor_response.file_descriptor_proto]
    haustra = [f for f in files if f.package == "haustra.v1"]
    if not haustra or "Reconstruction" not in [s.name for s in haustra[0].service]:
        fail("reflection did not serve haustra.v1's file descriptor with the Reconstruction service")
    methods = {m.name for m in haustra[0].service[0].method}
    if not {"Stream", "GetModel", "CloseSession"} <= methods:
        fail(f"Reconstruction lacks methods in the served descriptor: {sorted(methods)}")
    if responses[2].error_response.error_code != grpc.StatusCode.NOT_FOUND.value[0]:
        fail("an unknown symbol should give a NOT_FOUND error response")


def case_bench(args, tmp):
    seq = os.path.join(tmp, "phantom")
    synth(args.haustra, seq, 5)
    # The server as deployed warms its pipelines up before it listens: every worker's frames ran
    # and got poses (2 workers x 3 frames).
    server = Server(args.server, extra=("--workers", "2", "--warm-up-frames", "3"))
    out = run([args.haustra, "bench", "--server", server.address, "--sessions", "3", "--fps", "20",
               "--frames", "5", "--sequence", seq])
    bad = run([args.haustra, "bench", "--server", server.address, "--sequence",
               os.path.join(tmp, "no-such-sequence")])
    log = server.stop()
    warm = re.search(r"event=warm_up frames=(\d+) posed=(\d+)", log)
    if not warm or warm.group(1) != "6" or int(warm.group(2)) < 4:
        fail("the server's warm-up should run 6 frames and pose most of them:\n" + log)
    if log.index("event=warm_up") > log.index("event=server_started"):
        fail("the warm-up must come before the server starts listening:\n" + log)
    if out.returncode != 0:
        fail(f"haustra bench failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    last = out.stdout.strip().splitlines()[-1]
    fields = dict(f.split("=", 1) for f in last.split()[2:])
    if not last.startswith("bench OK:") or fields.get("updates") != "15" or \
            fields.get("missing") != "0" or fields.get("failed") != "0" or \
            fields.get("phase") != "spread":
        fail("unexpected bench summary: " + last)
    if float(fields["p99_ms"]) <= 0.0 or float(fields["p50_ms"]) > float(fields["p99_ms"]):
        fail("bench percentiles are not ordered: " + last)
    if bad.returncode == 0:
        fail("bench on a missing sequence must fail")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", choices=["sdk", "replay", "reconnect", "restart", "keepalive",
                                           "capacity", "reflection",
                                           "bench"], required=True)
    parser.add_argument("--server", required=True)
    parser.add_argument("--haustra", required=True)
    parser.add_argument("--stubs", required=True)
    parser.add_argument("--sdk", required=True)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="haustra-cli-test-") as tmp:
        {"sdk": case_sdk, "replay": case_replay, "reconnect": case_reconnect,
         "restart": case_restart, "keepalive": case_keepalive, "capacity": case_capacity,
         "reflection": case_reflection, "bench": case_bench}[args.case](args, tmp)
    print("PASS")


if __name__ == "__main__":
    main()
