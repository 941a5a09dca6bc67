#!/usr/bin/env bash
# Set up NOCS Studio in ./.venv on a Debian/Ubuntu machine with Python >= 3.10.
#   bash scripts/setup.sh          the tool
#   bash scripts/setup.sh --test   the tool plus what the test suite needs
# Idempotent: a second run only checks. Without root (and without sudo), the system library that
# open3d needs (libusb-1.0-0) is unpacked into .venv/sysroot and preloaded by the venv's Python.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[ "${1:-}" = "--test" ] && want_test=1
PYTHON=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-2.14.1}
TORCHVISION_VERSION=${TORCHVISION_VERSION:-0.29.1}

as_root() {
  if [ "$(id -u)" = 0 ]; then "$@"
  elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then sudo "$@"
  else return 1
  fi
}

apt_install() {   # apt_install PKG...: install Debian packages if we may; 1 if we cannot
  as_root true 2>/dev/null || return 1
  as_root apt-get install -y -qq "$@" >/dev/null 2>&1 ||
    { as_root apt-get update -qq >/dev/null && as_root apt-get install -y -qq "$@" >/dev/null; }
}

"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' ||
  { echo "setup: Python >= 3.10 is needed ($PYTHON is $("$PYTHON" -V 2>&1))" >&2; exit 1; }

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv 2>/dev/null || {
    rm -rf .venv
    apt_install python3-venv || { echo "setup: '$PYTHON -m venv' failed; install python3-venv" >&2; exit 1; }
    "$PYTHON" -m venv .venv
  }
fi

# open3d's wheel links against libusb-1.0.so.0.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if ! apt_install libusb-1.0-0; then
    echo "setup: no root: unpacking libusb-1.0-0 into .venv/sysroot" >&2
    tmp=$(mktemp -d)
    (cd "$tmp" && apt-get download libusb-1.0-0 >/dev/null)
    dpkg-deb -x "$tmp"/libusb-1.0-0_*.deb .venv/sysroot
    rm -rf "$tmp"
    lib=$(find "$PWD/.venv/sysroot" -name 'libusb-1.0.so.0' | head -n 1)
    site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
    echo "import ctypes; ctypes.CDLL('$lib', mode=ctypes.RTLD_GLOBAL)" > "$site/nocs_studio_libusb.pth"
  fi
fi

extras=""
[ "$want_test" = 1 ] && extras="[test]"
log=.venv/pip-install.log
# The torch pair is pinned here (pyproject only asks for a range) so that every machine gets the
# same, tested build; pip skips it when it is already installed.
if ! { .venv/bin/python -m pip install "torch==$TORCH_VERSION" "torchvision==$TORCHVISION_VERSION" &&
       .venv/bin/python -m pip install -e ".$extras"; } >"$log" 2>&1; then
  grep -v '^WARNING: Location' "$log" | tail -n 30 >&2
  echo "setup: pip install failed (full log: $log)" >&2
  exit 1
fi
# Browser tests drive Debian's Chromium through Playwright (never `playwright install`: it downloads).
if [ "$want_test" = 1 ] && ! command -v chromium >/dev/null; then
  apt_install chromium || echo "setup: no root: chromium not installed, browser tests will be skipped" >&2
fi

.venv/bin/python -c 'import nocs_studio, viewer, open3d' || { echo "setup: the install did not import" >&2; exit 1; }
echo "setup: ready (.venv)" >&2
