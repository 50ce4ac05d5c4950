#!/usr/bin/env bash
# Checks what the set-up needs before it starts, and says what to install instead of failing
# later with a traceback. Usage: tools/check_env.sh PYTHON
set -u
py="${1:-python3.11}"
fail=0
arch=$(uname -m)
if [ "$arch" != "x86_64" ]; then
  echo "set-up: this machine is $arch; the ROS 2 Jazzy wheels on PyPI (ros-jazzy-*) exist only for x86_64 Linux." >&2
  fail=1
fi
if ! command -v "$py" >/dev/null 2>&1; then
  echo "set-up: '$py' not found. Install CPython 3.11 (the ROS wheels are built for cp311), e.g. 'apt-get install python3.11 python3.11-venv' or pyenv, or run make PYTHON=/path/to/python3.11." >&2
  fail=1
else
  ver=$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)
  if [ -z "$ver" ]; then
    echo "set-up: '$py' is on PATH but does not run. Install CPython 3.11 or run make PYTHON=/path/to/python3.11." >&2
    fail=1
  elif [ "$ver" != "3.11" ]; then
    echo "set-up: '$py' is Python $ver; the ROS 2 Jazzy wheels need exactly Python 3.11. Run make PYTHON=/path/to/python3.11." >&2
    fail=1
  elif ! "$py" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    echo "set-up: '$py' has no venv/ensurepip module; install it (Debian: apt-get install python3.11-venv)." >&2
    fail=1
  fi
fi
for tool in cmake gcc g++ make; do
  if ! command -v "$tool" >/dev/null 2>&1; then
    echo "set-up: '$tool' not found; building dexrl_msgs needs it (Debian: apt-get install cmake build-essential)." >&2
    fail=1
  fi
done
if command -v cmake >/dev/null 2>&1; then
  cv=$(cmake --version | head -1 | awk '{print $3}')
  if [ "$(printf '%s\n3.21\n' "$cv" | sort -V | head -1)" != "3.21" ]; then
    echo "set-up: cmake $cv is too old; dexrl_msgs needs cmake >= 3.21 (pip install cmake, or a newer Debian)." >&2
    fail=1
  fi
fi
exit $fail
