#!/usr/bin/env bash
# Create or update the project's virtual environment from the pinned files.
# Idempotent: when the venv's stamp matches the hash of the pinned files it returns at once.
# Usage: environment/setup_env.sh            (venv in .venv, or $MAPEXRL_VENV)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${MAPEXRL_VENV:-$root/.venv}"
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null 2>&1 || py=python3

# The browser of tests/test_study_browser.py: Debian's chromium, installed where we may (root with
# apt; MAPEXRL_NO_CHROMIUM=1 to skip). Instant when it is there; without it that test is skipped.
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
   && [ "${MAPEXRL_NO_CHROMIUM:-0}" != 1 ]; then
  echo "[setup] installing Chromium (Debian package 'chromium') for the browser test"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
    || echo "[setup] warning: could not install chromium; tests/test_study_browser.py will be skipped" >&2
fi

with_ray="${MAPEXRL_WITH_RAY:-0}"   # 1: also the optional Ray backend (requirements-ray.txt)
stamp_of() {
  { cat "$root/environment/requirements.txt" "$root/environment/lock.txt" "$root/pyproject.toml"
    [ "$with_ray" = 1 ] && cat "$root/environment/requirements-ray.txt"; true; } \
    | sha256sum | cut -d' ' -f1
}
want="$(stamp_of)"
if [ -x "$venv/bin/python" ] && [ -f "$venv/.mapexrl-stamp" ] \
   && [ "$(cat "$venv/.mapexrl-stamp")" = "$want" ]; then
  exit 0
fi

version="$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$version" != "3.11" ]; then
  echo "error: mapexrl needs Python 3.11 (found $version at $(command -v "$py")); set PYTHON=..." >&2
  exit 1
fi
echo "[setup] creating/updating the environment in $venv (pinned: environment/requirements.txt)"
[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check pip==25.3
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  -r "$root/environment/requirements.txt" -c "$root/environment/lock.txt"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
  --no-build-isolation -e "$root"
if [ "$with_ray" = 1 ]; then
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r "$root/environment/requirements-ray.txt" -c "$root/environment/lock.txt"
fi
echo "$want" > "$venv/.mapexrl-stamp"
echo "[setup] environment ready"
