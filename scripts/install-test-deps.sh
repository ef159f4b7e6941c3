#!/usr/bin/env bash
# Installs the tools the interop tests use: stock pymavlink (with its
# mavlogdump.py script), pinned. Quick and silent when already installed.
set -euo pipefail

PYMAVLINK_VERSION="2.4.50"
PYTHON="${PYTHON:-python3}"

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "install-test-deps: $PYTHON not found; install Python 3 first" >&2
  exit 1
fi

installed="$("$PYTHON" -c 'import importlib.metadata as m; print(m.version("pymavlink"))' 2>/dev/null || true)"
if [ "$installed" = "$PYMAVLINK_VERSION" ] && command -v mavlogdump.py >/dev/null 2>&1; then
  exit 0
fi

echo "install-test-deps: installing pymavlink $PYMAVLINK_VERSION (found: ${installed:-none})"
"$PYTHON" -m pip install --quiet --disable-pip-version-check "pymavlink==$PYMAVLINK_VERSION"

if ! command -v mavlogdump.py >/dev/null 2>&1; then
  echo "install-test-deps: mavlogdump.py is not on PATH after installing pymavlink" >&2
  echo "  (pip put its scripts in: $("$PYTHON" -c 'import sysconfig; print(sysconfig.get_path("scripts"))'))" >&2
  exit 1
fi
