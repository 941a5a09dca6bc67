#!/usr/bin/env bash
# Set up NOCS Studio in ./.venv on a Debian/Ubuntu machine with Python >= 3.10.
#   bash scripts/setup.sh          the tool
#   bash scripts/setup.sh --test   the tool plus what the test suite needs (pytest, playwright, chromium)
# Environment:
#   NOCS_TORCH_INDEX_URL   install the torch pair from this index instead (pip's --index-url, for
#                          those two packages only), e.g. https://download.pytorch.org/whl/cpu for
#                          the CPU-only build; set it before the first set-up (or after rm -rf .venv)
#   TORCH_VERSION, TORCHVISION_VERSION   override the pinned, tested pair
#   PYTHON                 the interpreter that creates .venv (default python3)
# A re-run checks in about a second: .venv/.nocs-setup-stamp holds a hash of everything the install
# depends on (pyproject.toml, this script, the torch pins and index, the extras, the Python version);
# pip runs only when that hash changed or a quick import check fails. Without root (and without
# sudo), the system library that open3d needs (libusb-1.0-0) is unpacked into .venv/sysroot and
# preloaded by the venv's Python. pip's output is shown and also kept in .venv/pip-install.log.
set -Eeuo pipefail
cd "$(dirname "$0")/.."

want_test=0
case "${1:-}" in
  "") ;;
  --test) want_test=1 ;;
  *) echo "setup: unknown argument '$1' (usage: bash scripts/setup.sh [--test])" >&2; exit 2 ;;
esac
PYTHON=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-2.14.1}
TORCHVISION_VERSION=${TORCHVISION_VERSION:-0.29.1}
NOCS_TORCH_INDEX_URL=${NOCS_TORCH_INDEX_URL:-}
stamp=.venv/.nocs-setup-stamp
log=.venv/pip-install.log
total=$((5 + want_test))
step_no=0
started=$(date +%s%N)

elapsed() {   # elapsed: seconds since the start, to a tenth
  local ns=$(( $(date +%s%N) - started ))
  printf '%d.%d s' $((ns / 1000000000)) $((ns / 100000000 % 10))
}

# Anything that fails without its own message still says where, in one line.
trap 'echo "setup: step $step_no/$total failed (line $LINENO: $BASH_COMMAND)" >&2' ERR

step() {   # step TEXT: announce the next numbered step
  step_no=$((step_no + 1))
  echo "setup [$step_no/$total] $* (at $(elapsed))" >&2
}

fail() {   # fail TEXT: the one line that says what went wrong, then exit 1
  echo "setup: step $step_no/$total failed: $*" >&2
  exit 1
}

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

stamp_of() {   # stamp_of EXTRAS: the hash a finished install with these extras leaves in $stamp
  { cat pyproject.toml scripts/setup.sh
    echo "torch=$TORCH_VERSION torchvision=$TORCHVISION_VERSION index=$NOCS_TORCH_INDEX_URL"
    echo "extras=$1 python=$(.venv/bin/python -V 2>&1)"
  } | sha256sum | cut -d' ' -f1
}

quick_check() {   # quick_check: the installed packages are the ones asked for (no heavy imports)
  .venv/bin/python - "$PWD" "$TORCH_VERSION" "$TORCHVISION_VERSION" "$want_test" <<'EOF' 2>/dev/null
import ctypes, importlib.metadata as md, importlib.util as iu, sys
root, torch_v, vision_v, want_test = sys.argv[1:]
assert md.version("torch").split("+")[0] == torch_v
assert md.version("torchvision").split("+")[0] == vision_v
for name in ["nocs_studio", "annotate", "viewer"]:       # the editable install of this checkout
    assert iu.find_spec(name).origin.startswith(root + "/"), name
names = ["open3d", "viser", "cv2", "trimesh", "scipy"] + (["pytest", "playwright"] if want_test == "1" else [])
assert all(iu.find_spec(n) is not None for n in names)
ctypes.CDLL("libusb-1.0.so.0")                           # what open3d links against
EOF
}

browser_for_tests() {   # Browser tests drive Debian's Chromium through Playwright (never `playwright install`: it downloads).
  if command -v chromium >/dev/null || command -v chromium-browser >/dev/null; then
    echo "  chromium: $(command -v chromium || command -v chromium-browser)" >&2
  elif apt_install chromium; then
    echo "  chromium: installed with apt-get" >&2
  else
    echo "  chromium: no root: not installed, browser tests will be skipped" >&2
  fi
}

run_pip() {   # run_pip WHAT ARGS...: pip install ARGS, its output on the terminal and in $log
  local what=$1 rc=0
  shift
  echo "+ pip install $*" >>"$log"
  # Unbuffered so that pip's lines appear as they happen; the filter drops a warning that a pip
  # configuration with file:// indexes prints per package (the log keeps everything).
  PYTHONUNBUFFERED=1 .venv/bin/python -m pip install "$@" 2>&1 | tee -a "$log" |
    sed -u "/^WARNING: Location '.*' is ignored: it is neither a file nor a directory/d" >&2 || rc=$?
  [ "$rc" = 0 ] || fail "pip could not install $what (exit $rc; the lines above are the end of its output; full log: $log)"
}

command -v "$PYTHON" >/dev/null || { echo "setup: $PYTHON not found: install Python >= 3.10 (or set PYTHON)" >&2; exit 1; }
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' ||
  { echo "setup: Python >= 3.10 is needed ($PYTHON is $("$PYTHON" -V 2>&1))" >&2; exit 1; }

# Nothing changed since the last finished install: check and stop. A test install also serves a plain one.
if [ -x .venv/bin/python ] && [ -f "$stamp" ]; then
  have=$(cat "$stamp")
  if { [ "$have" = "$(stamp_of test)" ] || { [ "$want_test" = 0 ] && [ "$have" = "$(stamp_of base)" ]; }; } &&
     quick_check; then
    [ "$want_test" = 1 ] && { command -v chromium >/dev/null || command -v chromium-browser >/dev/null || browser_for_tests; }
    echo "setup: .venv is up to date (checked in $(elapsed); rm $stamp to force a full install)" >&2
    exit 0
  fi
fi

step "Python and .venv"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv 2>/dev/null || {
    rm -rf .venv
    apt_install python3-venv || fail "'$PYTHON -m venv' failed; install python3-venv"
    "$PYTHON" -m venv .venv
  }
  echo "  created .venv with $(.venv/bin/python -V 2>&1)" >&2
else
  echo "  using .venv ($(.venv/bin/python -V 2>&1))" >&2
fi
rm -f "$stamp"
: >"$log"

step "system library libusb-1.0-0 (open3d links against it)"
if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "  present" >&2
elif [ -n "$(find .venv/sysroot -name 'libusb-1.0.so.0' 2>/dev/null | head -n 1)" ]; then
  echo "  present in .venv/sysroot" >&2
elif apt_install libusb-1.0-0; then
  echo "  installed with apt-get" >&2
else
  echo "  no root: unpacking libusb-1.0-0 into .venv/sysroot" >&2
  tmp=$(mktemp -d)
  (cd "$tmp" && apt-get download libusb-1.0-0 >/dev/null) || fail "apt-get download libusb-1.0-0 failed"
  dpkg-deb -x "$tmp"/libusb-1.0-0_*.deb .venv/sysroot
  rm -rf "$tmp"
fi
lib=$(find "$PWD/.venv/sysroot" -name 'libusb-1.0.so.0' 2>/dev/null | head -n 1 || true)
if [ -n "$lib" ]; then
  site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  echo "import ctypes; ctypes.CDLL('$lib', mode=ctypes.RTLD_GLOBAL)" >"$site/nocs_studio_libusb.pth"
fi

# The torch pair is pinned here (pyproject only asks for a range) so that every machine gets the
# same, tested build; pip skips it when it is already installed. The figures are measured with the
# default (CUDA) build from PyPI, see the README's Quickstart.
have_torch=$(.venv/bin/python -c 'import importlib.metadata as m; print(m.version("torch"))' 2>/dev/null || true)
if [ -n "$have_torch" ]; then
  step "torch $TORCH_VERSION + torchvision $TORCHVISION_VERSION"
  echo "  torch $have_torch is installed: pip keeps a build that matches the pin (rm -rf .venv to change builds)" >&2
  run_pip "torch==$TORCH_VERSION torchvision==$TORCHVISION_VERSION" \
    ${NOCS_TORCH_INDEX_URL:+--index-url "$NOCS_TORCH_INDEX_URL"} "torch==$TORCH_VERSION" "torchvision==$TORCHVISION_VERSION"
elif [ -n "$NOCS_TORCH_INDEX_URL" ]; then
  step "torch $TORCH_VERSION + torchvision $TORCHVISION_VERSION from $NOCS_TORCH_INDEX_URL"
  echo "  (the CPU-only build is about 0.2 GB of wheels instead of 3.0 GB)" >&2
  run_pip "torch==$TORCH_VERSION torchvision==$TORCHVISION_VERSION from $NOCS_TORCH_INDEX_URL" \
    --index-url "$NOCS_TORCH_INDEX_URL" "torch==$TORCH_VERSION" "torchvision==$TORCHVISION_VERSION"
else
  step "torch $TORCH_VERSION + torchvision $TORCHVISION_VERSION (PyPI's CUDA build)"
  echo "  3.0 GB of wheels (torch 0.55 GB, NVIDIA CUDA libraries 2.2 GB, triton 0.25 GB), 5.3 GB once" >&2
  echo "  installed: about 3 min on 2 cores with a fast link (at 10 MB/s the download alone is 5 min)," >&2
  echo "  most of it unpacking, when pip prints nothing. A CPU-only machine can take the 0.2 GB CPU build:" >&2
  echo "  rm -rf .venv; NOCS_TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh" >&2
  run_pip "torch==$TORCH_VERSION torchvision==$TORCHVISION_VERSION" \
    "torch==$TORCH_VERSION" "torchvision==$TORCHVISION_VERSION"
fi

extras=""
[ "$want_test" = 1 ] && extras="[test]"
step "nocs-studio and its dependencies (pip install -e .$extras; about 2 min, open3d is 0.9 GB of it)"
run_pip "nocs-studio (pip install -e .$extras)" -e ".$extras"

if [ "$want_test" = 1 ]; then
  step "chromium for the browser tests"
  browser_for_tests
fi

step "import check"
if ! err=$(.venv/bin/python -c 'import torch, torchvision, nocs_studio, annotate, viewer, open3d' 2>&1); then
  echo "$err" >>"$log"
  fail "the install did not import: $(echo "$err" | tail -n 1) (traceback at the end of $log)"
fi
quick_check || fail "the installed versions are not the ones asked for (see $log)"
stamp_of "$([ "$want_test" = 1 ] && echo test || echo base)" >"$stamp"
echo "setup: ready (.venv, $(du -sh .venv 2>/dev/null | cut -f1), $(elapsed))" >&2
