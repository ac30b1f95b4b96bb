#!/usr/bin/env bash
# Debian packages the project needs, installed only when missing (needs root or sudo):
#   scripts/system-deps.sh demo   Mesa's EGL and llvmpipe (the headless renderer): what
#                                 `make demo` needs;
#   scripts/system-deps.sh        that, plus Chromium (browser tests), PostgreSQL (the test
#                                 suite runs on SQLite and PostgreSQL), Node.js (the glTF
#                                 validator, three.js), Blender (its glTF importer plays
#                                 the exported clips) and nginx (the deploy test): what
#                                 `make test` needs;
#   scripts/system-deps.sh build  a C++ compiler only: what `pip install` needs to build
#                                 meshoptimizer (an sdist), before anything else.
set -euo pipefail
need=()
command -v g++ >/dev/null 2>&1 || need+=(g++)
if [ "${1:-all}" != build ]; then
  for pkg in libegl1 libgl1-mesa-dri libegl-mesa0; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
  done
fi
if [ "${1:-all}" = all ]; then
  [ -x /usr/bin/chromium ] || need+=(chromium)
  ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || need+=(postgresql)
  command -v npm >/dev/null 2>&1 || need+=(nodejs npm)   # the glTF validator (npm)
  command -v nginx >/dev/null 2>&1 || [ -x /usr/sbin/nginx ] || need+=(nginx-light)  # the deploy test
  command -v blender >/dev/null 2>&1 || need+=(blender)            # the exported clips' test
  dpkg -s python3-numpy >/dev/null 2>&1 || need+=(python3-numpy)   # Blender's glTF importer
fi
[ ${#need[@]} -eq 0 ] && exit 0
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "installing Debian packages: ${need[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
