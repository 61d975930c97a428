#!/usr/bin/env bash
# Build the test copies of vision_msgs and tf2_msgs (test/interfaces/) and install them into
# .venv, so that the detector's Detection2DArray and camera_driver's TF are tested for real.
#   bash scripts/build_test_interfaces.sh      (scripts/setup_env.sh --test runs it)
# Neither package is on PyPI; a ROS install has the real ones (apt: ros-jazzy-vision-msgs,
# ros-jazzy-tf2-msgs). test/interfaces/ holds only the messages saccade_ros publishes, with
# the upstream field definitions, so their type hashes (RIHS01) are the real packages' and
# the test copies talk to a real ROS graph. colcon + ament_cmake + the rosidl generators come
# from PyPI (requirements-test.txt); cmake and a C/C++ compiler from Debian.
# Skipped while test/interfaces/ is unchanged and both packages import (a stamp in .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv
SRC=test/interfaces
BUILD=build/test_interfaces
STAMP=$VENV/.test-interfaces.sha256
WANT=$( (cd "$SRC" && find . -type f -print0 | sort -z | xargs -0 sha256sum) | sha256sum | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ] \
  && "$VENV/bin/python" -c 'import vision_msgs.msg, tf2_msgs.msg' 2>/dev/null; then
  echo "[interfaces] vision_msgs and tf2_msgs test copies are up to date (rm $STAMP to rebuild)"
  exit 0
fi
missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v g++ >/dev/null 2>&1 || missing+=(g++)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "[interfaces] installing ${missing[*]} from Debian"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "[interfaces] ${missing[*]} not found: install them to build the test interfaces" >&2
    exit 1
  fi
fi
rm -rf "$BUILD"
mkdir -p "$(dirname "$BUILD")"
echo "[interfaces] building vision_msgs and tf2_msgs (test copies) in $BUILD"
# The wheels' CMake files find each other through AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH =
# the venv. RPATH $ORIGIN: the generated libraries find each other without LD_LIBRARY_PATH.
if ! PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" "$VENV/bin/colcon" \
  --log-base "$BUILD/log" build \
  --base-paths "$SRC/vision_msgs" "$SRC/tf2_msgs" \
  --build-base "$BUILD/build" --install-base "$BUILD/install" --merge-install \
  --cmake-args -DBUILD_TESTING=OFF "-DPython3_EXECUTABLE=$VENV/bin/python" \
  "-DCMAKE_PREFIX_PATH=$VENV" '-DCMAKE_INSTALL_RPATH=$ORIGIN;$ORIGIN/../../..' \
  >"$BUILD.log" 2>&1; then
  tail -40 "$BUILD.log" >&2
  echo "[interfaces] build failed; full log: $BUILD.log" >&2
  exit 1
fi
# Into the venv's prefix, where the ROS wheels put theirs: libraries and Python packages
# under lib/, the definitions and the ament index under share/.
cp -a "$BUILD/install/lib/." "$VENV/lib/"
for d in vision_msgs tf2_msgs ament_index; do
  mkdir -p "$VENV/share/$d"
  cp -a "$BUILD/install/share/$d/." "$VENV/share/$d/"
done
"$VENV/bin/python" -c 'import vision_msgs.msg, tf2_msgs.msg'
echo "$WANT" >"$STAMP"
echo "[interfaces] ready: vision_msgs, tf2_msgs (test copies) in $VENV"
