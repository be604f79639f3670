// The security flags every network command of the `haustra` CLI takes, in one place so the
// names are the same everywhere. Header-only; include it only from files that already use CLI11.
#pragma once

#include <CLI/CLI.hpp>

#include "client/credentials.h"

namespace haustra::client {

// Adds --tls-ca, --tls-cert, --tls-key, --tls-server-name, --tls, --token to `command`.
// After parsing, pass WithEnvironmentFallbacks(*options) to CreateChannel.
inline void AddClientSecurityFlags(CLI::App& command, ClientSecurityOptions* options) {
  command.add_option("--tls-ca", options->tls_ca,
                     "PEM CA the server certificate must chain to; turns TLS on [HAUSTRA_TLS_CA]");
  command.add_option("--tls-cert", options->tls_cert,
                     "PEM client certificate for mutual TLS [HAUSTRA_TLS_CERT]");
  command.add_option("--tls-key", options->tls_key,
                     "PEM private key of --tls-cert [HAUSTRA_TLS_KEY]");
  command.add_option("--tls-server-name", options->tls_server_name,
                     "name to verify the server certificate against [HAUSTRA_TLS_SERVER_NAME]");
  command.add_flag("--tls", options->use_tls, "TLS with the system's roots [HAUSTRA_TLS=1]");
  command.add_option("--token", options->token,
                     "bearer token, or @FILE to read it from a file; prefer HAUSTRA_TOKEN, "
                     "which stays out of `ps` [HAUSTRA_TOKEN]");
}

}  // namespace haustra::client
