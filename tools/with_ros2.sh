#!/usr/bin/env bash
# Run a command with ROS 2 Jazzy sourced where one is available, so that `make test` runs the
# ROS 2 tests for real there and skips them (with the reason) elsewhere. Looked for, in order:
#   1. a ROS 2 already sourced in this shell (ROS_DISTRO set and `ros2` on PATH);
#   2. /opt/ros/jazzy (a user's ROS 2 machine);
#   3. this team's and CI's test fixture: $VSA_ROS2_ACTIVATE, else ../shared/ros2/activate.sh beside
#      the checkout, else beside the main checkout of a `git worktree`.
# VSA_CUBEBOT_NO_ROS2=1 skips the look-up (the ROS 2 tests then skip). Prints which one it used.
set -u
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
found=""
fixtures=("${VSA_ROS2_ACTIVATE:-}" "$here/../shared/ros2/activate.sh")
common=$(git -C "$here" rev-parse --path-format=absolute --git-common-dir 2>/dev/null || true)
[ -n "$common" ] && fixtures+=("$(dirname "$common")/../shared/ros2/activate.sh")
if [ "${VSA_CUBEBOT_NO_ROS2:-0}" = 1 ]; then
  found="none (VSA_CUBEBOT_NO_ROS2=1)"
  # a ROS 2 sourced in the calling shell would still be found by the tests: hide it
  unset ROS_DISTRO AMENT_PREFIX_PATH
  export PYTHONPATH=$(printf '%s' "${PYTHONPATH:-}" | tr ':' '\n' | grep -v -e '/opt/ros/' -e 'vsa-ros2-jazzy' | paste -sd:)
elif [ -n "${ROS_DISTRO:-}" ] && command -v ros2 >/dev/null 2>&1; then
  found="already sourced ($ROS_DISTRO)"
elif [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck disable=SC1091
  set +u; source /opt/ros/jazzy/setup.bash && found="/opt/ros/jazzy"; set -u
else
  for fixture in "${fixtures[@]}"; do
    [ -n "$fixture" ] && [ -f "$fixture" ] || continue
    if ! command -v zstd >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      echo "== with_ros2: installing zstd (needed to unpack the ROS 2 fixture)"
      { apt-get update -qq && apt-get install -y -qq zstd; } >/dev/null 2>&1
    fi
    # shellcheck disable=SC1090
    set +u
    if source "$fixture"; then
      found="test fixture $(cd "$(dirname "$fixture")" && pwd)"
      export VSA_ROS2_ACTIVATE_USED="$fixture"   # bench/bench_ros2_tests.py times a fresh set-up of it
    else
      echo "== with_ros2: $fixture could not be used (see its message above)"
    fi
    set -u
    break
  done
fi
# The fixture is unpacked without bytecode, and with PYTHONDONTWRITEBYTECODE set (as here) Python
# never writes any: every ros2 CLI call and rclpy node then compiled ros2cli, launch and rclpy from
# source (`ros2 --help`: 0.67 -> 0.44 s CPU once compiled). Compile it once, beside the sources, as an
# apt install of ROS 2 does; a lock keeps parallel runs from compiling it twice.
if [ -n "${VSA_ROS2_FIXTURE:-}" ] && [ -d "$VSA_ROS2_FIXTURE/lib" ] && [ ! -f "$VSA_ROS2_FIXTURE/.vsa-bytecode" ]; then
  fixture_py=$(head -1 "$(command -v ros2)" | sed -n 's|^#!||p')
  (
    flock 9
    [ -f "$VSA_ROS2_FIXTURE/.vsa-bytecode" ] && exit 0
    echo "== with_ros2: compiling the fixture's Python to bytecode (once)"
    "${fixture_py:-python3}" -m compileall -q -j 0 "$VSA_ROS2_FIXTURE/lib" >/dev/null 2>&1
    touch "$VSA_ROS2_FIXTURE/.vsa-bytecode"
  ) 9>"$VSA_ROS2_FIXTURE/.vsa-bytecode.lock"
fi
echo "== ROS 2 for the tests: ${found:-none found (ROS 2 tests will skip)}"
exec "$@"
