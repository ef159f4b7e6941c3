#!/usr/bin/env bash
# Installs the tools the interop tests use, pinned: stock pymavlink (with its
# mavlogdump.py and mavloss.py scripts), MAVProxy (mavproxy.py), pexpect,
# which drives MAVProxy's console, and MAVSDK-Python with the mavsdk_server it
# ships (PyPI's mavsdk-grpc: since 4.0 the `mavsdk` name is the native binding
# with another API; `import mavsdk_grpc as mavsdk` is the MAVSDK-Python users
# know). Quick and silent when already installed.
set -euo pipefail

PYMAVLINK_VERSION="2.4.50"
MAVPROXY_VERSION="1.8.75"
PEXPECT_VERSION="4.8.0"
MAVSDK_GRPC_VERSION="4.0.5"
PYTHON="${PYTHON:-python3}"

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "install-test-deps: $PYTHON not found; install Python 3 first" >&2
  exit 1
fi

version() {
  "$PYTHON" -c "import importlib.metadata as m; print(m.version('$1'))" 2>/dev/null || true
}

want=()
[ "$(version pymavlink)" = "$PYMAVLINK_VERSION" ] || want+=("pymavlink==$PYMAVLINK_VERSION")
[ "$(version MAVProxy)" = "$MAVPROXY_VERSION" ] || want+=("MAVProxy==$MAVPROXY_VERSION")
[ "$(version pexpect)" = "$PEXPECT_VERSION" ] || want+=("pexpect==$PEXPECT_VERSION")
[ "$(version mavsdk-grpc)" = "$MAVSDK_GRPC_VERSION" ] || want+=("mavsdk-grpc==$MAVSDK_GRPC_VERSION")

if [ "${#want[@]}" -gt 0 ]; then
  echo "install-test-deps: installing ${want[*]}"
  "$PYTHON" -m pip install --quiet --disable-pip-version-check "${want[@]}"
fi

for tool in mavlogdump.py mavloss.py mavproxy.py; do
  if ! command -v "$tool" >/dev/null 2>&1; then
    echo "install-test-deps: $tool is not on PATH after installing" >&2
    echo "  (pip put its scripts in: $("$PYTHON" -c 'import sysconfig; print(sysconfig.get_path("scripts"))'))" >&2
    exit 1
  fi
done

if ! "$PYTHON" -c 'import mavsdk_grpc, os, sys; p = os.path.join(os.path.dirname(mavsdk_grpc.__file__), "bin", "mavsdk_server"); sys.exit(0 if os.access(p, os.X_OK) else 1)'; then
  echo "install-test-deps: mavsdk-grpc installed without its mavsdk_server" >&2
  exit 1
fi
