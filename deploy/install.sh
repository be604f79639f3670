#!/usr/bin/env bash
# Installs everything Haustra needs to build, test and run, from Debian 12's packages.
# Idempotent: it does nothing when every package is already there. Used by the README's
# commands, .ci/run and the Dockerfile's build stage alike.
#   deploy/install.sh            build + test dependencies
#   deploy/install.sh --runtime  only the shared libraries the server and client need at run time
set -euo pipefail

build_packages=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler grpc-proto
  libopencv-dev libeigen3-dev libspdlog-dev libabsl-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev libjpeg62-turbo-dev zlib1g-dev
  python3 python3-grpcio python3-protobuf python3-yaml openssl
)
# Runtime: what the binaries link (tests/deploy checks it against `ldd` of the built binaries);
# optflow and ximgproc live in Debian's libopencv-contrib406.
runtime_packages=(
  libgrpc++1.51 libprotobuf32 libspdlog1.10 libjpeg62-turbo zlib1g
  libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 libopencv-video406
  libopencv-videoio406 libopencv-calib3d406 libopencv-contrib406 ca-certificates
)

packages=("${build_packages[@]}")
if [[ "${1:-}" == "--runtime" ]]; then packages=("${runtime_packages[@]}"); fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install.sh: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install.sh: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
