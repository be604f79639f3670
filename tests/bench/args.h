// key=value arguments of the development tools (bam_tune, flow_probe): argv[2...].
#pragma once

#include <string>

namespace haustra::bench {

// The value of the first argv[i >= 2] of the form key=value, else def.
inline std::string Arg(int argc, char** argv, const std::string& key, const std::string& def) {
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind(key + "=", 0) == 0) return a.substr(key.size() + 1);
  }
  return def;
}

}  // namespace haustra::bench
