#!/usr/bin/env bash
# Runs every test of the workspace: the one command the README gives and .ci/run calls.
# Works on a fresh clone, as root or not; installs what it needs itself.
set -euo pipefail
cd "$(dirname "$0")/.."

# The figures test renders PNG text and needs a TrueType font.
font=/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf
if [ -z "${UGV_FONT:-}" ] && [ ! -f "$font" ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "== installing fonts-dejavu-core (PNG figures)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q fonts-dejavu-core >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null && apt-get install -y -q fonts-dejavu-core >/dev/null; }
  else
    echo "need $font (Debian: apt-get install fonts-dejavu-core) or UGV_FONT=/path/to/font.ttf" >&2
    exit 1
  fi
fi

# Third-party protocol peers (eclipse-zenoh, …) in a venv the tests find at target/pyenv.
venv=target/pyenv
if ! cmp -s tests/requirements.txt "$venv/.requirements" 2>/dev/null; then
  echo "== installing the Python peers (tests/requirements.txt) into $venv"
  if ! python3 -m venv "$venv" 2>/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      apt-get install -y -q python3-venv >/dev/null 2>&1 ||
        { apt-get update -q >/dev/null && apt-get install -y -q python3-venv >/dev/null; }
    fi
    python3 -m venv "$venv"
  fi
  "$venv/bin/pip" install -q --disable-pip-version-check -r tests/requirements.txt
  cp tests/requirements.txt "$venv/.requirements"
fi

# The dashboard's browser tests: Debian's Chromium, driven by playwright-core from npm.
if [ -z "${UGV_CHROMIUM:-}" ] && ! command -v chromium >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "== installing chromium (the dashboard's browser tests)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q chromium >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }
  else
    echo "need chromium (Debian: apt-get install chromium) or UGV_CHROMIUM=/path/to/chrome" >&2
    exit 1
  fi
fi
if ! cmp -s tests/browser/package-lock.json tests/browser/node_modules/.installed-lock 2>/dev/null; then
  echo "== installing playwright-core (tests/browser) with npm"
  if ! command -v npm >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get install -y -q nodejs npm >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null && apt-get install -y -q nodejs npm >/dev/null; }
  fi
  (cd tests/browser && npm ci --no-audit --no-fund --silent &&
    cp package-lock.json node_modules/.installed-lock)
fi

# A one-off CI build gains nothing from incremental caches, which take gigabytes of disk.
if [ -n "${CI:-}" ]; then export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"; fi

echo "== format"
cargo fmt --all -- --check
echo "== the control core builds as no_std"
cargo build -q -p ugv-control --no-default-features
echo "== clippy"
cargo clippy -q --workspace --all-targets -- -D warnings
echo "== tests"
cargo test -q --workspace
echo "== kernel CAN (vcan: native, or a Debian kernel under QEMU)"
tests/vcan/run.sh
