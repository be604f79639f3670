#!/usr/bin/env bash
# Tests deploy/install.sh's logic without touching the machine: dpkg-query, apt-get, sudo and
# id are stand-ins on PATH that report a chosen set of packages as missing and record what
# would have been run. Usage: install_script_test.sh PATH/TO/install.sh
set -uo pipefail
install_sh="${1:?usage: install_script_test.sh INSTALL_SH}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fake="$work/bin"
mkdir -p "$fake"

# dpkg-query -W -f='${Status}' PKG: installed unless PKG is in $FAKE_MISSING.
cat >"$fake/dpkg-query" <<'EOF'
#!/usr/bin/env bash
pkg="${!#}"
for m in $FAKE_MISSING; do [[ "$m" == "$pkg" ]] && exit 1; done
printf 'install ok installed'
EOF
cat >"$fake/apt-get" <<'EOF'
#!/usr/bin/env bash
echo "apt-get $*" >>"$FAKE_LOG"
[[ "${FAKE_APT_FAIL:-0}" == 1 && "$1" == install ]] && exit 100
exit 0
EOF
cat >"$fake/sudo" <<'EOF'
#!/usr/bin/env bash
echo "sudo" >>"$FAKE_LOG"
exec "$@"
EOF
cat >"$fake/id" <<'EOF'
#!/usr/bin/env bash
echo "${FAKE_UID:-0}"
EOF
chmod +x "$fake"/*

failures=0
run() {  # name expected_rc args... ; sets $out and $log
  local name="$1" expected="$2"
  shift 2
  : >"$work/log"
  out="$(PATH="$fake:$PATH" FAKE_LOG="$work/log" bash "$install_sh" "$@" 2>&1)"
  local rc=$?
  log="$(cat "$work/log")"
  if [[ "$rc" != "$expected" ]]; then
    echo "FAIL $name: exit $rc, expected $expected"; echo "$out"; failures=$((failures + 1))
    return 1
  fi
  return 0
}
expect() {  # name condition-description command...
  local name="$1"
  shift
  if ! "$@"; then echo "FAIL $name"; echo "--- output: $out"; echo "--- log: $log"; failures=$((failures + 1)); fi
}

# 1. Everything present: exit 0, no apt-get at all (idempotent re-run).
export FAKE_MISSING="" FAKE_UID=0 FAKE_APT_FAIL=0
if run all-present 0; then
  expect all-present-message grep -q "all [0-9]* packages present" <<<"$out"
  expect all-present-no-apt test -z "$log"
fi
if run all-present-runtime 0 --runtime; then
  expect all-present-runtime-no-apt test -z "$log"
fi

# 2. Two build packages missing, as root: update, then install exactly those two, no sudo.
export FAKE_MISSING="cmake libgrpc++-dev"
if run missing-as-root 0; then
  expect missing-update grep -q "^apt-get update" <<<"$log"
  expect missing-install grep -qE "^apt-get install .*-y.*--no-install-recommends cmake libgrpc\+\+-dev$" <<<"$log"
  expect missing-no-sudo bash -c '! grep -q sudo <<<"$1"' _ "$log"
fi

# 3. Not root: through sudo.
export FAKE_UID=1000
if run missing-as-user 0; then
  expect missing-as-user-sudo grep -q "^sudo" <<<"$log"
fi
export FAKE_UID=0

# 4. --runtime: only the runtime list; a missing build package is not its business.
export FAKE_MISSING="cmake libgrpc++1.51"
if run runtime 0 --runtime; then
  expect runtime-installs-runtime grep -qE "install .* libgrpc\+\+1\.51$" <<<"$log"
  expect runtime-not-build bash -c '! grep -q cmake <<<"$1"' _ "$log"
fi

# 5. apt-get failing makes the script fail.
export FAKE_MISSING="cmake" FAKE_APT_FAIL=1
run apt-failure 100 || true

if [[ $failures -ne 0 ]]; then
  echo "install_script_test: $failures failure(s)"
  exit 1
fi
echo "install_script_test: all cases passed"
