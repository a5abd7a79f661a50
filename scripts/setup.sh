#!/usr/bin/env bash
# Creates the virtual environment and installs bagreg into it (editable, with dev tools and
# the rerun extra).
# Used by `make demo` and `make test`; safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

# Open3D loads libusb-1.0 at import time and libvulkan for offscreen rendering.
missing=()
for pkg in libusb-1.0-0 libvulkan1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing Debian packages: ${missing[*]}"
    apt-get install -y -q "${missing[@]}" >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q "${missing[@]}" >/dev/null; }
  else
    echo "setup: Open3D needs the Debian packages ${missing[*]}; install them with:" >&2
    echo "  sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

# A headless browser for the test that opens the HTML view (optional: the test skips without
# one). Installed only as root with apt; a failure here changes nothing else.
if ! command -v chromium-headless-shell >/dev/null 2>&1 && [ "$(id -u)" = 0 ] \
  && command -v apt-get >/dev/null 2>&1; then
  echo "setup: installing chromium-headless-shell (the HTML view's browser test)"
  apt-get install -y -q chromium-headless-shell >/dev/null 2>&1 \
    || { apt-get update -q >/dev/null 2>&1 \
      && apt-get install -y -q chromium-headless-shell >/dev/null 2>&1; } \
    || echo "setup: chromium-headless-shell did not install; the browser test will skip" >&2
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV with $("$PYTHON" --version)"
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
# torch first and pinned: an unpinned torch pulled in by a dependency would be a CUDA build.
"$VENV/bin/python" -m pip install -q torch==2.13.0 2>&1 | grep -v '^WARNING: Location' || true
# rerun is an optional extra for users; the tests (and CI) exercise it, so setup installs it
"$VENV/bin/python" -m pip install -q -e '.[dev,rerun]' 2>&1 | grep -v '^WARNING: Location' || true
"$VENV/bin/python" -c "import bagreg, open3d, torch" \
  || { echo "setup: the installation is incomplete (see the pip output above)" >&2; exit 1; }
# Go-ICP (optional baseline): py-goicp ships only as source and builds only with these exact
# build tools, outside pip's build isolation. A failure here leaves the method unavailable
# (`bagreg methods` says so, its tests skip), nothing else. BAGREG_GOICP=0 skips it.
install_goicp() {
  local log="$VENV/goicp-build.log"
  "$VENV/bin/python" -m pip install "setuptools==80.10.2" "cython==3.0.12" \
    "autowrap==0.22.11" >"$log" 2>&1 || return 1
  "$VENV/bin/python" -m pip install --no-build-isolation "py-goicp==0.0.4" >>"$log" 2>&1 \
    || return 1
  "$VENV/bin/python" -c "import py_goicp"
}
if [ "${BAGREG_GOICP:-1}" != 0 ] && ! "$VENV/bin/python" -c "import py_goicp" 2>/dev/null; then
  echo "setup: building py-goicp (Go-ICP, about a minute)"
  if install_goicp; then
    echo "setup: Go-ICP installed"
  else
    echo "setup: py-goicp did not build ($VENV/goicp-build.log); goicp stays unavailable" >&2
  fi
fi
# The carton search's compiled loops (Numba) are compiled once into their cache here, not on
# a user's first `bagreg locate` (about a minute).
echo "setup: compiling the carton search's kernels (about a minute, once)"
"$VENV/bin/python" scripts/warm_kernels.py
touch "$VENV/.installed"
echo "setup: ready ($VENV)"
