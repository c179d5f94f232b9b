#!/usr/bin/env bash
# Builds the ROS interface packages under interfaces/ (tf2_msgs/TFMessage) into a venv that holds the pinned ROS 2
# wheels, which lay out a ROS prefix inside it ($VENV/share, lib, include). Needs cmake and a C compiler; ~30 s.
# Usage: scripts/build_interfaces.sh VENV
set -euo pipefail
VENV=$(cd "${1:?usage: build_interfaces.sh VENV}" && pwd)
ROOT=$(cd "$(dirname "$0")/.." && pwd)
for tool in cmake cc; do
    command -v $tool >/dev/null || { echo "build_interfaces: $tool is missing (apt-get install cmake gcc)"; exit 1; }
done
"$VENV/bin/python" -m pip install -q -r "$ROOT/requirements-interfaces.txt"
# the wheels were built in a manylinux container: their exported CMake targets name its Python and numpy include
# folders, which CMake rejects as missing; point them at this venv's
PYINC=$("$VENV/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
NPINC=$("$VENV/bin/python" -c "import numpy; print(numpy.get_include())")
{ grep -rl '/opt/python/cp311-cp311/' "$VENV/share" --include='*.cmake' || true; } | xargs -r sed -i \
    -e "s#/opt/python/cp311-cp311/include/python3.11#$PYINC#g" \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NPINC#g"
export PATH=$VENV/bin:$PATH AMENT_PREFIX_PATH=$VENV CMAKE_PREFIX_PATH=$VENV
export LD_LIBRARY_PATH=$VENV/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
mkdir -p "$ROOT/build/interfaces"
for package in "$ROOT"/interfaces/*/; do
    name=$(basename "$package")
    build="$ROOT/build/interfaces/$name"
    rm -rf "$build"
    cmake -S "$package" -B "$build" -DCMAKE_INSTALL_PREFIX="$VENV" -DCMAKE_BUILD_TYPE=Release \
        -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF >"$build.log" 2>&1 \
        && cmake --build "$build" -j2 >>"$build.log" 2>&1 && cmake --install "$build" >>"$build.log" 2>&1 \
        || { tail -20 "$build.log"; echo "build_interfaces: $name failed (log: $build.log)"; exit 1; }
done
"$VENV/bin/python" -c "from tf2_msgs.msg import TFMessage; TFMessage()" \
    || { echo "build_interfaces: tf2_msgs was built but does not import"; exit 1; }
echo "build_interfaces: tf2_msgs installed into $VENV"
