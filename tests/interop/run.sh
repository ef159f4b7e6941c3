#!/usr/bin/env bash
# Interop test: builds sitl-bridge, serves one vehicle on free ports, drives it
# with stock MAVProxy through pexpect (tests/interop/mavproxy_test.py: mission
# upload/download, fence and rally refused, no fence breach, ALT_HOLD and
# FOLLOW by name), flies it with stock pymavlink (tests/interop/interop_test.py)
# and with stock MAVSDK (tests/interop/mavsdk_test.py), stops the bridge, and reads the
# .tlog it wrote with pymavlink's mavlogdump.py and mavloss.py. Exits non-zero if
# anything failed. Needs scripts/install-test-deps.sh to have run.
set -euo pipefail
cd "$(dirname "$0")/../.."

PYTHON="${PYTHON:-python3}"
work="$(mktemp -d)"
bridge_pid=""
cleanup() {
  if [ -n "$bridge_pid" ] && kill -0 "$bridge_pid" 2>/dev/null; then
    kill -TERM "$bridge_pid" 2>/dev/null || true
    wait "$bridge_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

cargo build --quiet -p sitl-bridge --bin sitl-bridge
target_dir="$(cargo metadata --format-version 1 --no-deps | "$PYTHON" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')"
bin="$target_dir/debug/sitl-bridge"

# Port 0: the system picks free ports, the bridge prints them.
"$bin" serve --vehicles 1 --speedup 5 --base-port 0 --logs "$work/logs" \
  >"$work/stdout" 2>"$work/stderr" &
bridge_pid=$!

port=""
for _ in $(seq 1 100); do
  port="$(sed -n 's/^vehicle 0 sysid 1 gcs tcp:[0-9.]*:\([0-9]*\) .*/\1/p' "$work/stdout")"
  [ -n "$port" ] && break
  if ! kill -0 "$bridge_pid" 2>/dev/null; then break; fi
  sleep 0.1
done
if [ -z "$port" ]; then
  echo "interop: the bridge did not report its ports" >&2
  cat "$work/stdout" "$work/stderr" >&2
  exit 1
fi
echo "interop: sitl-bridge serving vehicle 1 on tcp:127.0.0.1:$port"

status=0
# MAVProxy first (it expects a fresh vehicle in STABILIZE), then pymavlink.
mkdir -p "$work/mavproxy"
timeout 120 "$PYTHON" tests/interop/mavproxy_test.py --port "$port" --workdir "$work/mavproxy" || {
  status=1
  cat "$work/mavproxy/mavproxy.out" >&2 || true
}
timeout 300 "$PYTHON" tests/interop/interop_test.py flight --port "$port" || status=1
# MAVSDK last: its mavsdk_server (from the mavsdk-grpc package) connects out to
# the same port, flies a takeoff, a mission round trip, FOLLOW and a landing.
timeout 240 "$PYTHON" tests/interop/mavsdk_test.py --port "$port" || status=1

# Ctrl-C as a user would: the bridge flushes its logs and exits 0.
kill -INT "$bridge_pid"
if ! wait "$bridge_pid"; then
  echo "interop: sitl-bridge did not exit cleanly on SIGINT" >&2
  cat "$work/stderr" >&2
  status=1
fi
bridge_pid=""
tail -n 1 "$work/stdout"

timeout 180 "$PYTHON" tests/interop/interop_test.py tlog --tlog "$work/logs/vehicle1.tlog" || status=1
exit "$status"
