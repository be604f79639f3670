// Network addresses as gRPC spells them ("host:port", "[v6]:port", "ipv4:...", "dns:///...",
// "unix:..."), shared by the server (which listens) and the client (which dials): both must agree
// on what counts as loopback, since plain text and bearer tokens are allowed only there.
#pragma once

#include <string>

#include "absl/strings/string_view.h"

namespace haustra::net {

// Host part of "host:port", "[v6]:port", a bare IPv6 literal or a bare host; a gRPC "ipv4:",
// "ipv6:", "dns:///" or "dns:" scheme prefix is dropped. "" for an unterminated "[".
std::string HostOf(absl::string_view address);

// True when the address never leaves the machine: a unix socket, "localhost" (or a name under
// ".localhost"), 127.0.0.0/8, ::1 or an IPv4-mapped 127.x address.
bool IsLoopbackAddress(absl::string_view address);

}  // namespace haustra::net
