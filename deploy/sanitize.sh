#!/usr/bin/env bash
# The deep stage of CI: the core (core/, its libraries and their tests: common, io, calib,
# synth, eval, pipeline) built with AddressSanitizer and UndefinedBehaviorSanitizer, and its
# tests run under them; any report fails the run. The server and the client (gRPC, protobuf)
# are left out: their ASan build alone took ~20 min on 2 cores, past the deep stage's budget.
# Builds into SANITIZE_BUILD_DIR (default build-sanitize/) and removes it afterwards unless
# KEEP_SANITIZE_BUILD=1 (the disk of a CI machine is small).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build_dir="${SANITIZE_BUILD_DIR:-$root/build-sanitize}"
"$root/deploy/install.sh"
flags="-O1 -g1 -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined"
cmake -S "$root" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=None \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
tests=(common_test io_test calib_test synth_test eval_test pipeline_test)
cmake --build "$build_dir" --parallel "${JOBS:-$(nproc)}" --target "${tests[@]}"
export ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:abort_on_error=0"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
status=0
for t in "${tests[@]}"; do
  bin="$(find "$build_dir/tests" -name "$t" -type f -perm -u+x | head -1)"
  echo "== $t (AddressSanitizer + UndefinedBehaviorSanitizer)"
  if ! "$bin" --gtest_brief=1; then status=1; fi
done
[[ "${KEEP_SANITIZE_BUILD:-0}" == 1 ]] || rm -rf "$build_dir"
exit "$status"
