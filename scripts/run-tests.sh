#!/usr/bin/env bash
# Set up (system packages included) and run the whole test suite under a virtual X server.
#   bash scripts/run-tests.sh [PYTEST_ARGS...]   (everything: no -m filter; the fast subset is -m "not slow")
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh testing
# napari and pyvistaqt need a real X server with OpenGL (QT_QPA_PLATFORM=offscreen has none).
unset QT_QPA_PLATFORM
export QT_API=pyqt6
exec xvfb-run -a -s "-screen 0 1600x1200x24" .venv/bin/python -m pytest "$@"
