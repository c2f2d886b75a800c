#!/usr/bin/env bash
# Sets up what the project needs on a fresh machine: Mesa's EGL (for headless GL) when it is
# missing and we may install it, and the virtual environment .venv with the pinned packages.
# Safe to run again: it does only what is missing.
#   VENV=.venv42 REQUIREMENTS=requirements-blender42.txt tools/setup.sh   (the Blender 4.2 LTS venv)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
REQUIREMENTS=${REQUIREMENTS:-requirements.txt}
if [ "$VENV" = .venv42 ] && [ "$REQUIREMENTS" = requirements.txt ]; then REQUIREMENTS=requirements-blender42.txt; fi

need_egl=0
for lib in libEGL.so.1 libEGL_mesa.so.0; do
    ldconfig -p 2>/dev/null | grep -q "$lib" || need_egl=1
done
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || [ -e /usr/lib/aarch64-linux-gnu/dri/swrast_dri.so ] || need_egl=1
if [ "$need_egl" = 1 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing Mesa EGL (libegl1 libegl-mesa0 libgl1-mesa-dri)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
    else
        echo "setup: Mesa EGL is missing; install libegl1 libegl-mesa0 libgl1-mesa-dri (GPU tests will be skipped)" >&2
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    PY=${PYTHON:-}
    if [ -z "$PY" ]; then
        for c in python3.11 python3; do
            if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then PY=$c; break; fi
        done
    fi
    [ -n "$PY" ] || { echo "setup: bpy (4.2 and 5.0) needs CPython 3.11; set PYTHON=/path/to/python3.11" >&2; exit 1; }
    echo "setup: creating $VENV with $PY"
    "$PY" -m venv "$VENV"
fi
stamp="$VENV/.requirements.sha"
want=$(sha256sum "$REQUIREMENTS" | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "setup: installing $REQUIREMENTS into $VENV"
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQUIREMENTS"
    echo "$want" > "$stamp"
fi
