"""Transport security for Haustra clients in Python: TLS with a CA file, a client certificate
(mutual TLS), a bearer token. The same options and environment fallbacks as the `haustra` CLI
(client/credentials.h): HAUSTRA_TLS_CA, HAUSTRA_TLS_CERT, HAUSTRA_TLS_KEY,
HAUSTRA_TLS_SERVER_NAME, HAUSTRA_TLS=1, HAUSTRA_TOKEN ("@PATH" reads the token from a file).

    from haustra_security import SecurityOptions, secure_channel
    options = SecurityOptions(tls_ca="ca.crt", token="@token").with_environment()
    channel = secure_channel("haustra.example.org:50051", options)
"""
import dataclasses
import ipaddress
import os
from typing import Mapping, Optional

import grpc


@dataclasses.dataclass
class SecurityOptions:
    tls_ca: str = ""           # PEM CA the server certificate must chain to; turns TLS on
    tls_cert: str = ""         # PEM client certificate (mutual TLS), with tls_key
    tls_key: str = ""
    tls_server_name: str = ""  # name to verify the server certificate against
    use_tls: bool = False      # TLS with the system's roots
    token: str = ""            # bearer token, or "@PATH"

    @property
    def tls_enabled(self) -> bool:
        return self.use_tls or bool(self.tls_ca) or bool(self.tls_cert)

    def with_environment(self, environ: Optional[Mapping[str, str]] = None) -> "SecurityOptions":
        """Fills empty fields from HAUSTRA_* variables; fields already set win."""
        env = os.environ if environ is None else environ
        merged = dataclasses.replace(self)
        for field, name in (("tls_ca", "HAUSTRA_TLS_CA"), ("tls_cert", "HAUSTRA_TLS_CERT"),
                            ("tls_key", "HAUSTRA_TLS_KEY"), ("token", "HAUSTRA_TOKEN")):
            if not getattr(merged, field) and env.get(name):
                setattr(merged, field, env[name])
        if not merged.use_tls:
            merged.use_tls = env.get("HAUSTRA_TLS", "").lower() in ("1", "true", "yes", "on")
        if merged.tls_enabled and not merged.tls_server_name and env.get("HAUSTRA_TLS_SERVER_NAME"):
            merged.tls_server_name = env["HAUSTRA_TLS_SERVER_NAME"]
        return merged


def add_arguments(parser) -> None:
    """Adds --tls-ca, --tls-cert, --tls-key, --tls-server-name, --tls, --token to an argparse parser."""
    parser.add_argument("--tls-ca", default="", help="PEM CA of the server certificate; turns TLS on [HAUSTRA_TLS_CA]")
    parser.add_argument("--tls-cert", default="", help="PEM client certificate for mutual TLS [HAUSTRA_TLS_CERT]")
    parser.add_argument("--tls-key", default="", help="PEM key of --tls-cert [HAUSTRA_TLS_KEY]")
    parser.add_argument("--tls-server-name", default="", help="name to verify the server certificate against [HAUSTRA_TLS_SERVER_NAME]")
    parser.add_argument("--tls", action="store_true", help="TLS with the system's roots [HAUSTRA_TLS=1]")
    parser.add_argument("--token", default="", help="bearer token or @FILE; prefer HAUSTRA_TOKEN [HAUSTRA_TOKEN]")


def options_from_arguments(args, environ: Optional[Mapping[str, str]] = None) -> SecurityOptions:
    return SecurityOptions(tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key,
                           tls_server_name=args.tls_server_name, use_tls=args.tls,
                           token=args.token).with_environment(environ)


def is_loopback_target(target: str) -> bool:
    """True for 127.0.0.0/8, ::1, localhost, unix sockets: where plain text stays on the machine."""
    if target.startswith(("unix:", "unix-abstract:")):
        return True
    for scheme in ("ipv4:", "ipv6:", "dns:///", "dns:"):
        if target.startswith(scheme):
            target = target[len(scheme):]
            break
    if target.startswith("["):
        host = target[1:target.find("]")] if "]" in target else ""
    elif target.count(":") == 1:
        host = target.split(":")[0]
    else:
        host = target
    host = host.lower()
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return False
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return address.is_loopback


def _read(path: str, what: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError("cannot read %s '%s': %s" % (what, path, e.strerror)) from None


def _resolve_token(token: str) -> str:
    if token.startswith("@"):
        token = _read(token[1:], "token file").decode().strip()
        if not token:
            raise ValueError("token file is empty")
    if any(c <= " " or c > "~" for c in token):
        raise ValueError("bearer token contains whitespace or non-ASCII characters")
    return token


class _BearerInterceptor(grpc.UnaryUnaryClientInterceptor, grpc.UnaryStreamClientInterceptor,
                         grpc.StreamUnaryClientInterceptor, grpc.StreamStreamClientInterceptor):
    """Adds the token to every call over plain text to loopback (gRPC sends call credentials
    only over secure channels)."""

    def __init__(self, token: str):
        self._metadata = ("authorization", "Bearer " + token)

    def _details(self, details):
        metadata = list(details.metadata or []) + [self._metadata]
        return _CallDetails(details.method, details.timeout, metadata, details.credentials,
                            getattr(details, "wait_for_ready", None),
                            getattr(details, "compression", None))

    def intercept_unary_unary(self, continuation, details, request):
        return continuation(self._details(details), request)

    def intercept_unary_stream(self, continuation, details, request):
        return continuation(self._details(details), request)

    def intercept_stream_unary(self, continuation, details, requests):
        return continuation(self._details(details), requests)

    def intercept_stream_stream(self, continuation, details, requests):
        return continuation(self._details(details), requests)


class _CallDetails(grpc.ClientCallDetails):
    def __init__(self, method, timeout, metadata, credentials, wait_for_ready, compression):
        self.method = method
        self.timeout = timeout
        self.metadata = metadata
        self.credentials = credentials
        self.wait_for_ready = wait_for_ready
        self.compression = compression


def secure_channel(target: str, options: SecurityOptions, channel_options=()) -> grpc.Channel:
    """A channel to `target` with TLS / client certificate / token as `options` say. Refuses to
    send a token in plain text to a non-loopback target (ValueError)."""
    if bool(options.tls_cert) != bool(options.tls_key):
        raise ValueError("a client certificate needs its key and vice versa (--tls-cert with --tls-key)")
    token = _resolve_token(options.token) if options.token else ""
    channel_options = list(channel_options)
    if not options.tls_enabled:
        if token and not is_loopback_target(target):
            raise ValueError("refusing to send a bearer token in plain text to '%s': use TLS "
                             "(--tls-ca or --tls)" % target)
        channel = grpc.insecure_channel(target, options=channel_options)
        return grpc.intercept_channel(channel, _BearerInterceptor(token)) if token else channel
    credentials = grpc.ssl_channel_credentials(
        root_certificates=_read(options.tls_ca, "TLS CA file") if options.tls_ca else None,
        private_key=_read(options.tls_key, "TLS client key file") if options.tls_key else None,
        certificate_chain=_read(options.tls_cert, "TLS client certificate file") if options.tls_cert else None)
    if token:
        credentials = grpc.composite_channel_credentials(
            credentials, grpc.access_token_call_credentials(token))
    if options.tls_server_name:
        channel_options.append(("grpc.ssl_target_name_override", options.tls_server_name))
    return grpc.secure_channel(target, credentials, options=channel_options)
