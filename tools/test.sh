#!/bin/sh
# The README's test command: installs what the tests need when it is missing, then runs
# them.  Target: Debian 12 with python3 (and python3-venv), as root -- CI's condition;
# .ci/run calls exactly this.  Run as another user with something missing, it prints the
# one apt-get line to run and stops before doing anything else.
#
# What the tests need besides PyPI packages:
#   ffmpeg       -- sends the real H.264 stream over UDP loopback that agc run's
#                   low-latency stream input is tested against;
#   chromium     -- Debian's browser, driven by Playwright for the HMI's browser tests
#                   (/usr/bin/chromium; Playwright's own browser download is never used);
#   python3-venv -- the virtual environment the tests install agc into;
#   nodejs, npm  -- run MicroPython's 32-bit WebAssembly port (tests/mpy on 31-bit small
#                   ints, tools/mpytest.py --port wasm); the port itself is an npm package
#                   pinned in tools/wasm/package-lock.json and installed into
#                   tools/wasm/node_modules (git-ignored) by `npm ci`.  Debian 12's node 18
#                   runs it (as does a newer one already installed).
# Arguments are passed on to pytest (e.g. `tools/test.sh tests/protocol -x`).
set -eu
cd "$(dirname "$0")/.."

missing=""
command -v ffmpeg >/dev/null 2>&1 || missing="$missing ffmpeg"
[ -x /usr/bin/chromium ] || missing="$missing chromium"
python3 -c 'import ensurepip' >/dev/null 2>&1 || missing="$missing python3-venv"
{ command -v node && command -v npm; } >/dev/null 2>&1 || missing="$missing nodejs npm"
if [ -n "$missing" ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "tools/test.sh: installing Debian packages:$missing" >&2
        apt-get update -qq >/dev/null
        # shellcheck disable=SC2086  # the list is meant to split into words
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
    else
        echo "tools/test.sh: the tests need Debian packages that are not installed:$missing" >&2
        echo "run this once as root, then run tools/test.sh again:" >&2
        echo "    sudo apt-get install -y$missing" >&2
        exit 1
    fi
fi

# The WebAssembly port, at the version of the lock file: installed when absent or when the
# lock file changed since (npm keeps its own copy of what it installed in node_modules/).
if [ ! -f tools/wasm/node_modules/.package-lock.json ] ||
   [ tools/wasm/package-lock.json -nt tools/wasm/node_modules/.package-lock.json ]; then
    npm ci --prefix tools/wasm --no-audit --no-fund --loglevel=error >/dev/null
fi

python3 -m venv .venv
. .venv/bin/activate
pip install -q -e '.[test]'
exec pytest -q "$@"
