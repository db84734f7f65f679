#!/usr/bin/env bash
# Idempotent fresh-machine setup for lrbo (Debian/Ubuntu, CPU only).
#
#   bash scripts/setup.sh            # from the repository root (or anywhere)
#   bash scripts/setup.sh --browser  # also Debian's chromium, for the browser tests
#
# 1. system libraries open3d-cpu / vtk need (apt, only as root and only if missing)
# 2. .venv with python3.11 (or python3) if missing
# 3. pip install -r environment.txt (skipped when environment.txt and pyproject.toml are
#    unchanged since the last successful run; LRBO_SETUP_FORCE=1 forces it)
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
say() { echo "[setup] $*"; }

# --- 1. system packages -------------------------------------------------------------
APT_PACKAGES=(libusb-1.0-0 libgomp1 libegl1 libgl1)
for arg in "$@"; do
  case "$arg" in
    --browser) APT_PACKAGES+=(chromium) ;;
    *) say "ERROR: unknown option $arg (use --browser)"; exit 2 ;;
  esac
done
missing=()
if command -v dpkg >/dev/null 2>&1; then
  for p in "${APT_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
  done
fi
if [ ${#missing[@]} -eq 0 ]; then
  say "system packages: ok (${APT_PACKAGES[*]})"
elif [ "$(id -u)" -ne 0 ]; then
  say "WARNING: not root, skipping apt; missing: ${missing[*]} (sudo apt-get install -y ${missing[*]})"
elif ! command -v apt-get >/dev/null 2>&1; then
  say "WARNING: no apt-get; install these yourself: ${missing[*]}"
else
  say "apt-get install ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# --- 2. virtual environment ---------------------------------------------------------
if [ -x .venv/bin/python ]; then
  say "virtualenv: .venv exists ($(.venv/bin/python --version 2>&1))"
else
  PY=""
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1; then PY="$cand"; break; fi
  done
  if [ -z "$PY" ]; then
    say "ERROR: neither python3.11 nor python3 found"; exit 1
  fi
  ver="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  [ "$ver" = "3.11" ] || say "WARNING: $PY is Python $ver; environment.txt is pinned for 3.11"
  say "creating .venv with $PY (Python $ver)"
  "$PY" -m venv .venv
fi

# --- 3. Python packages -------------------------------------------------------------
stamp=.venv/.lrbo-setup-stamp
want="$(cat environment.txt pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ "${LRBO_SETUP_FORCE:-0}" != "1" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
   && [ -x .venv/bin/lrbo ]; then
  say "python packages: up to date with environment.txt"
else
  say "pip install --upgrade pip"
  .venv/bin/pip install -q --upgrade pip
  say "pip install -r environment.txt (first run downloads ~1 GB; takes a few minutes)"
  .venv/bin/pip install -q -r environment.txt
  echo "$want" > "$stamp"
fi
# dash (an open3d dependency) drops a legacy JupyterLab source extension that makes
# JupyterLab ask for a rebuild on every start; lrbo does not use it
legacy=.venv/share/jupyter/lab/extensions/dash-jupyterlab.tgz
if [ -f "$legacy" ]; then
  say "removing $legacy (unused; avoids JupyterLab's 'Build Recommended' dialog)"
  rm -f "$legacy"
fi
if ! v="$(.venv/bin/python -c 'import lrbo_lib; print(lrbo_lib.__version__)')"; then
  say "ERROR: lrbo_lib does not import in .venv; rerun with LRBO_SETUP_FORCE=1"
  exit 1
fi
say "done: lrbo $v in .venv -- try: .venv/bin/lrbo demo"
