#!/usr/bin/env python3
"""End-to-end tests of the real binaries on loopback: haustra-server on 127.0.0.1:0, then
  --case sdk     the Python SDK example streams a phantom sequence; RPCs of the SDK
  --case replay  `haustra health`, `haustra replay` vs `haustra eval` on the same sequence
Each case renders a small phantom with `haustra synth` and stops the server with SIGTERM
(which must exit 0 after draining)."""
import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile


def fail(message):
    print("FAIL: " + message)
    sys.exit(1)


class Server:
    def __init__(self, binary, extra=()):
        self.proc = subprocess.Popen([binary, "--listen", "127.0.0.1:0", *extra],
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
        sid = client.last_session_id
        if [x.session_id for x in client.list_sessions()] != [sid]:
            fail("list_sessions should hold exactly the open session")
        if client.get_session(sid).frames_processed != 6:
            fail("get_session: frames_processed != 6")
        header, folds, trajectory = client.model(sid)
        if header is None or header.next_frame_index != 6:
            fail("model header missing or wrong")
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
    rp = run([args.haustra, "replay", seq, "--server", server.address, "--out", replay_out,
              "--quiet"])
    if rp.returncode != 0:
        fail(f"haustra replay failed:\n{rp.stdout}\n{rp.stderr}")
    server.stop()
    down = run([args.haustra, "health", "--server", server.address, "--timeout", "1"])
    if down.returncode == 0:
        fail("haustra health exits 0 for a stopped server")
    for name in ["trajectory.tum", "folds.json"]:
        with open(os.path.join(eval_out, name)) as a, open(os.path.join(replay_out, name)) as b:
            if a.read() != b.read():
                fail(f"{name} differs between eval and replay")
    with open(os.path.join(eval_out, "frames.jsonl")) as a, \
            open(os.path.join(replay_out, "frames.jsonl")) as b:
        ea = [strip_timings(l) for l in a if l.strip()]
        rb = [strip_timings(l) for l in b if l.strip()]
    if ea != rb:
        fail("frames.jsonl differs between eval and replay (timings aside)")
    if len(ea) != 12:
        fail(f"frames.jsonl has {len(ea)} lines, expected 12")
    for name in ["contours.ply", "folds.ply"]:
        with open(os.path.join(replay_out, name)) as f:
            if not f.readline().startswith("ply"):
                fail(name + " is not a PLY file")
    # With ground truth, both print the same report tables.
    def tables(text):
        i = text.find("\n", text.find("frame status:"))
        return text[i:] if i >= 0 else ""
    if os.path.exists(os.path.join(eval_out, "report.json")):
        with open(os.path.join(eval_out, "report.json")) as a, \
                open(os.path.join(replay_out, "report.json")) as b:
            if json.load(a) != json.load(b):
                fail("report.json differs between eval and replay")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", choices=["sdk", "replay"], required=True)
    parser.add_argument("--server", required=True)
    parser.add_argument("--haustra", required=True)
    parser.add_argument("--stubs", required=True)
    parser.add_argument("--sdk", required=True)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="haustra-cli-test-") as tmp:
        {"sdk": case_sdk, "replay": case_replay}[args.case](args, tmp)
    print("PASS")


if __name__ == "__main__":
    main()
