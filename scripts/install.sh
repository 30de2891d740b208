#!/usr/bin/env bash
# Set up napari-skinps on a fresh Debian machine with Python 3.11: system libraries (Qt/OpenGL/X11, Xvfb), g++
# (the tests build the LED firmware for the host), a virtual environment in .venv and the package with the given
# extras. Idempotent; safe to re-run.
#   bash scripts/install.sh [EXTRAS]      e.g. EXTRAS=pyqt6 (default) or testing
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-pyqt6}"
PYTHON="${PYTHON:-python3}"

apt_packages=(
  python3-venv xvfb xauth libgl1 libegl1 libglib2.0-0 libdbus-1-3 libfontconfig1 libxkbcommon-x11-0
  libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxcb-xinerama0 libxcb-image0 libxcb-randr0
  libxcb-render-util0 libxcb-shape0 libxcb-xfixes0 libxrender1 libxi6
  g++
)
missing=()
for p in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing Debian packages: ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[${extras}]"
