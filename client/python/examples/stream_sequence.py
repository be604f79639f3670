#!/usr/bin/env python3
"""Streams a sequence folder through a Haustra server and prints each frame's update.

    PYTHONPATH=<build>/python:client/python /usr/bin/python3 \
        client/python/examples/stream_sequence.py SEQ --server 127.0.0.1:50051
Over TLS add --tls-ca CA.crt (mutual TLS: --tls-cert C.crt --tls-key C.key; token: --token @FILE
or HAUSTRA_TOKEN), as for the `haustra` CLI.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from haustra.v1 import haustra_pb2 as pb  # noqa: E402
from haustra_client import Client, read_sequence  # noqa: E402
import haustra_security  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("sequence", help="sequence folder (camera.yaml, frames/)")
    parser.add_argument("--server", default="127.0.0.1:50051")
    parser.add_argument("--pipeline", default="")
    haustra_security.add_arguments(parser)  # --tls-ca --tls-cert --tls-key --token ...
    args = parser.parse_args()

    seq = read_sequence(args.sequence)
    with Client(args.server, security=haustra_security.options_from_arguments(args)) as client:
        info = client.server_info()
        print(f"server {info.version}, pipelines {', '.join(info.pipelines)}")

        def show(update):
            status = pb.FrameStatus.Name(update.status)
            pose = ""
            if update.has_pose:
                t = update.world_from_frame.m
                pose = (f" world t = ({t[3]:.2f}, {t[7]:.2f}, {t[11]:.2f})"
                        f" confidence {update.pose_confidence:.2f}"
                        f" (rotation +- {update.pose_rotation_sigma_deg:.2f} deg)"
                        f" travelled {update.travel_distance_mm:.1f}, in {update.distance_from_start_mm:.1f}")
            if update.motion_source != pb.MOTION_SOURCE_UNSPECIFIED:
                pose += f" motion {pb.MotionSource.Name(update.motion_source)}"
            if update.epipolar_failure != pb.MOTION_FAILURE_UNSPECIFIED:
                pose += f" (epipolar: {pb.MotionFailure.Name(update.epipolar_failure)})"
            if update.reference_reason != pb.REFERENCE_REASON_UNSPECIFIED:
                pose += f" reference {pb.ReferenceReason.Name(update.reference_reason)}"
            lumen = (f" lumen {update.lumen.confidence:.2f}" if update.lumen.found else " no lumen")
            print(f"frame {update.index}: {status}{lumen} contours={len(update.contours)}{pose}")

        # Resumes after a dropped connection, reopens when the server lost the session, and
        # keeps every update it received whatever happens.
        result = client.stream_with_recovery(
            seq.session_config(pipeline=args.pipeline), seq.frames(), on_update=show,
            on_event=lambda text: print("stream: " + text, file=sys.stderr))
        count = len(result.updates)
        if not result.ok:
            print(f"stream failed: {result.error.code().name}: {result.error.details()}; "
                  f"{count} updates received, frames without one: {result.missing}",
                  file=sys.stderr)
            return 1
        session_id = client.last_session_id
        header, folds, trajectory = client.model(session_id)
        print(f"session {session_id}: {count} updates, {len(folds)} folds, "
              f"{len(trajectory)} poses, travelled {header.travel_distance_mm:.1f}, "
              f"{header.distance_from_start_mm:.1f} from the start")
        client.close_session(session_id)
    return 0 if count == len(seq.entries) else 1


if __name__ == "__main__":
    sys.exit(main())
