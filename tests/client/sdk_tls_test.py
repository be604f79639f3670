#!/usr/bin/python3
"""The Python SDK over TLS against the real haustra-server, with certificates made here by
tests/server/make_test_certs.sh (openssl):
  - mutual TLS + bearer tokens ("either suffices"): a client certificate and a token each give
    their identity (GetServerInfo.identity); no credentials -> UNAUTHENTICATED; a certificate
    from another CA with the same subject, plain text, or distrust of the server -> refused;
  - one identity cannot see another's session;
  - mutual TLS only: no certificate -> refused at the handshake;
  - tokens in plain text on loopback work; a token is never sent in plain text elsewhere.
Every socket is on 127.0.0.1.

Usage: sdk_tls_test.py --server HAUSTRA_SERVER --haustra HAUSTRA --stubs DIR --sdk DIR --certs SCRIPT
"""
import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import unittest

ARGS = None
ALICE_SUBJECT = "CN=alice,O=Haustra Test"
BOB_TOKEN = "bob-token-0123456789abcdef"


class Server:
    def __init__(self, extra):
        self.proc = subprocess.Popen([ARGS.server, "--listen", "127.0.0.1:0", "--warm-up-frames", "0",
                                      "--admission-other-processes", "false", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        m = re.search(r"listening on (\S+)", line)
        if not m:
            self.proc.kill()
            raise RuntimeError("server did not start: %r %s" % (line, self.proc.stderr.read()))
        self.target = "127.0.0.1:" + m.group(1).rsplit(":", 1)[1]

    def stop(self):
        """Stops the server (once) and returns its log."""
        if self.proc.returncode is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self.log = self.proc.stderr.read()
            self.proc.stdout.close()
            self.proc.stderr.close()
        return self.log


class SdkTlsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory(prefix="haustra-sdk-tls-")
        cls.pki = os.path.join(cls.tmp.name, "pki")
        subprocess.run(["bash", ARGS.certs, cls.pki], check=True, capture_output=True)
        cls.tokens = os.path.join(cls.tmp.name, "tokens")
        with open(cls.tokens, "w") as f:
            f.write("# token identity\n%s bob\n" % BOB_TOKEN)
        cls.seq = os.path.join(cls.tmp.name, "phantom")
        out = subprocess.run([ARGS.haustra, "synth", "--out", cls.seq, "--frames", "2", "--no-depth"],
                             capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError("haustra synth failed: " + out.stderr)
        sys.path[:0] = [ARGS.stubs, ARGS.sdk]

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def p(self, name):
        return os.path.join(self.pki, name)

    def start(self, *extra):
        server = Server(list(extra))
        self.addCleanup(server.stop)
        return server

    def either_server(self):
        return self.start("--tls-cert", self.p("server.crt"), "--tls-key", self.p("server.key"),
                          "--tls-client-ca", self.p("ca.crt"), "--tokens-file", self.tokens)

    def options(self, **kw):
        from haustra_security import SecurityOptions
        return SecurityOptions(**kw)

    def alice(self):
        return self.options(tls_ca=self.p("ca.crt"), tls_cert=self.p("client.crt"),
                            tls_key=self.p("client.key"))

    def identity(self, target, options):
        from haustra_client import Client
        with Client(target, security=options) as client:
            return client.server_info().identity

    def assert_refused(self, target, options, codes):
        import grpc
        with self.assertRaises(grpc.RpcError) as caught:
            self.identity(target, options)
        self.assertIn(caught.exception.code(), codes)

    def test_certificate_and_token_each_identify(self):
        server = self.either_server()
        self.assertEqual(self.identity(server.target, self.alice()), ALICE_SUBJECT)
        bob = self.options(tls_ca=self.p("ca.crt"), token=BOB_TOKEN)
        self.assertEqual(self.identity(server.target, bob), "bob")
        # The environment supplies what the arguments leave out.
        env = {"HAUSTRA_TLS_CA": self.p("ca.crt"), "HAUSTRA_TOKEN": BOB_TOKEN}
        self.assertEqual(self.identity(server.target, self.options().with_environment(env)), "bob")

    def test_refused_clients(self):
        import grpc
        server = self.either_server()
        self.assert_refused(server.target, self.options(tls_ca=self.p("ca.crt")),
                            [grpc.StatusCode.UNAUTHENTICATED])
        wrong = self.options(tls_ca=self.p("ca.crt"), token="not-a-known-token-0123456789")
        self.assert_refused(server.target, wrong, [grpc.StatusCode.UNAUTHENTICATED])
        impostor = self.options(tls_ca=self.p("ca.crt"), tls_cert=self.p("foreign.crt"),
                                tls_key=self.p("foreign.key"))
        self.assert_refused(server.target, impostor, [grpc.StatusCode.UNAVAILABLE])
        self.assert_refused(server.target, self.options(), [grpc.StatusCode.UNAVAILABLE])
        distrust = self.options(tls_ca=self.p("other-ca.crt"), tls_cert=self.p("client.crt"),
                                tls_key=self.p("client.key"))
        self.assert_refused(server.target, distrust, [grpc.StatusCode.UNAVAILABLE])

    def test_sessions_are_private_to_their_identity(self):
        import grpc
        from haustra_client import Client, read_sequence
        server = self.either_server()
        seq = read_sequence(self.seq)
        with Client(server.target, security=self.alice()) as alice:
            updates = list(alice.stream(seq.session_config(), seq.frames()))
            self.assertEqual(len(updates), 2)
            session_id = alice.last_session_id
            self.assertEqual([s.session_id for s in alice.list_sessions()], [session_id])
        bob_options = self.options(tls_ca=self.p("ca.crt"), token=BOB_TOKEN)
        with Client(server.target, security=bob_options) as bob:
            self.assertEqual(list(bob.list_sessions()), [])
            with self.assertRaises(grpc.RpcError) as caught:
                bob.get_session(session_id)
            self.assertIn(caught.exception.code(),
                          [grpc.StatusCode.NOT_FOUND, grpc.StatusCode.PERMISSION_DENIED])
            with self.assertRaises(grpc.RpcError) as caught:
                bob.close_session(session_id)
            self.assertIn(caught.exception.code(),
                          [grpc.StatusCode.NOT_FOUND, grpc.StatusCode.PERMISSION_DENIED])
        with Client(server.target, security=self.alice()) as alice:
            self.assertEqual(alice.get_session(session_id).session_id, session_id)

    def test_mutual_tls_only_requires_a_certificate(self):
        import grpc
        server = self.start("--tls-cert", self.p("server.crt"), "--tls-key", self.p("server.key"),
                            "--tls-client-ca", self.p("ca.crt"))
        self.assertEqual(self.identity(server.target, self.alice()), ALICE_SUBJECT)
        self.assert_refused(server.target, self.options(tls_ca=self.p("ca.crt")),
                            [grpc.StatusCode.UNAVAILABLE])

    def test_plain_text_tokens_stay_on_loopback(self):
        import grpc
        from haustra_client import Client
        server = self.start("--tokens-file", self.tokens)
        self.assertEqual(self.identity(server.target, self.options(token=BOB_TOKEN)), "bob")
        self.assert_refused(server.target, self.options(), [grpc.StatusCode.UNAUTHENTICATED])
        with self.assertRaises(ValueError):
            Client("10.1.2.3:50051", security=self.options(token=BOB_TOKEN))
        with self.assertRaises(ValueError):
            Client("10.1.2.3:50051", token=BOB_TOKEN)  # the older keyword, same rule

    def test_token_never_in_server_log(self):
        server = self.either_server()
        bob = self.options(tls_ca=self.p("ca.crt"), token=BOB_TOKEN)
        self.identity(server.target, bob)
        log = server.stop()
        self.assertNotIn(BOB_TOKEN, log)
        self.assertNotIn("PRIVATE KEY", log)


def main():
    global ARGS
    parser = argparse.ArgumentParser()
    for name in ("--server", "--haustra", "--stubs", "--sdk", "--certs"):
        parser.add_argument(name, required=True)
    ARGS, rest = parser.parse_known_args()
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()
