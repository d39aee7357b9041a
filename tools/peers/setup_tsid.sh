#!/usr/bin/env bash
# Install TSID (the peer of tools/bench_suite.py) into its own virtual environment.
#
# The tsid 1.10 wheel needs pinocchio 3.x binaries that do not run beside the project's pin 4.1,
# so TSID lives in a separate venv (default /tmp/tsid-venv, outside the repository; pass another
# folder as the first argument) with tsid 1.7.1, pin 3.4.0 and the cmeel urdfdom / tinyxml2 that
# pin 3.4.0 was built against. Two packaging repairs follow the install:
#   1. the wheel puts the compiled module `tsid_pywrap*.so` one folder above its package's
#      `__init__.py`; that folder gets the same `__init__.py` so that `import tsid` finds it;
#   2. the cmeel prefix's lib folder (pinocchio, tsid, eiquadprog, urdfdom shared libraries)
#      must be on the library path of the process that imports tsid (tools/peers/tsid_runner.py's
#      caller sets LD_LIBRARY_PATH; see docs/performance.md).
# Check: the last line runs `python -c "import tsid, pinocchio"` in the venv.
#
#   bash tools/peers/setup_tsid.sh [/tmp/tsid-venv]
set -euo pipefail
VENV="${1:-/tmp/tsid-venv}"
PY="${PYTHON:-python3.11}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
"$VENV/bin/pip" install -q --upgrade pip
# The versions this resolved to when measured (docs/performance.md); pinned for the same result.
"$VENV/bin/pip" install -q "tsid==1.7.1" "pin==3.4.0" "cmeel-urdfdom==4.0.1" "cmeel-tinyxml2==10.0.0" \
    "numpy==2.2.6" "eigenpy==3.10.3" "eiquadprog==1.2.9" "coal-library==3.0.1" "cmeel-boost==1.87.0.1" \
    "cmeel-assimp==5.4.3.1" "cmeel==0.62.0"
SITE="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
PREFIX="$SITE/cmeel.prefix"
# Repair 1: the wheel installs cmeel.prefix/.../site-packages/tsid/tsid_pywrap*.so with its
# __init__.py one folder further down (tsid/tsid/__init__.py), so `import tsid` finds a namespace
# package without the bindings. Give the folder of the compiled module the same __init__.py.
SO="$(find "$PREFIX" -type f -name 'tsid_pywrap*.so' | head -n 1)"
if [ -z "$SO" ]; then
    echo "setup_tsid: no tsid_pywrap*.so under $PREFIX" >&2
    exit 1
fi
SO_DIR="$(dirname "$SO")"
if [ ! -f "$SO_DIR/__init__.py" ]; then
    echo 'from .tsid_pywrap import *  # noqa: F403' > "$SO_DIR/__init__.py"
fi
# Repair 2: the cmeel lib folder on the library path (see tsid_env.sh).
LIB="$PREFIX/lib"
LD_LIBRARY_PATH="$LIB${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" "$VENV/bin/python" -c \
    'import tsid, pinocchio; print("tsid", tsid.__file__, "pinocchio", pinocchio.__version__)'
