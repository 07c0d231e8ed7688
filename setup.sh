#!/usr/bin/env bash
# Install the project (and, with --test, its test tools) into the current Python.
# Every package is pinned by requirements-lock.txt, the lock of the whole dependency set
# (transitive included) that CI passed with; it is made by pip-tools from pyproject.toml and
# constraints.txt (the torch pin: this machine's on-disk 2.13.0 CPU build):
#   pip-compile --extra test --extra ray --extra replay --extra onnx --extra companion --extra compile --constraint constraints.txt --strip-extras \
#     --no-emit-index-url --no-emit-trusted-host --no-emit-find-links \
#     --output-file requirements-lock.txt pyproject.toml
# The offscreen renderer needs EGL and Mesa (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri);
# they are installed with apt-get when missing and this runs as root, else named.
# Then the compiled build (README, Compiled build): the hot modules compiled with mypyc into
# .compiled/, only when a compiled module's source changed since the last build; one line says
# what it did (or why nothing: no C compiler, VISAFE_PURE_PYTHON=1); the pure-Python path runs
# wherever there is no valid build.
set -euo pipefail
cd "$(dirname "$0")"
extras="[compile]"
# --test adds the test tools and every optional extra (Ray, the replay recorder, ONNX Runtime,
# ZeroMQ), so the suite exercises each of them
if [[ "${1:-}" == "--test" ]]; then extras="[test,ray,replay,onnx,companion,compile]"; fi
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
  else
    echo "setup.sh: libEGL.so.1 not found: install EGL + Mesa (e.g. libegl1 libegl-mesa0 libgl1-mesa-dri) for the renderer" >&2
  fi
fi
python3 -m pip install --quiet --disable-pip-version-check -c requirements-lock.txt -e ".${extras}"
python3 -m visafe_sim_compiled.build
