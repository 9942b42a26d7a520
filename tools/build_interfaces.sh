#!/usr/bin/env bash
# Build and install a rosidl interface package (ament_cmake) into the venv prefix, so that rclpy in the
# venv finds the generated types with no extra environment. Usage: build_interfaces.sh VENV PKG_DIR...
# Idempotent: a package whose sources have not changed since its last install is skipped.
set -euo pipefail
venv=$(cd "$1" && pwd); shift
py="$venv/bin/python"
export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" PATH="$venv/bin:$PATH"
repo=$(cd "$(dirname "$0")/.." && pwd)
fix="$repo/tools/cmake/fix_wheel_python_includes.cmake"
for src in "$@"; do
  src=$(cd "$src" && pwd)
  name=$(basename "$src")
  stamp="$venv/share/$name/.gem_occ_build_stamp"
  sum=$(cd "$src" && find . -type f \( -name '*.msg' -o -name '*.srv' -o -name CMakeLists.txt -o -name package.xml \) -print0 \
        | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$sum" ] && "$py" -c "import $name.msg" 2>/dev/null; then
    echo "interfaces: $name up to date"; continue
  fi
  extra=()
  # Apply the include-path workaround only when the wheels carry the build machine's path.
  if grep -qs "/opt/python/cp311-cp311" "$venv"/share/std_msgs/cmake/*.cmake && [ ! -d /opt/python/cp311-cp311/include ]; then
    extra+=("-DCMAKE_PROJECT_INCLUDE=$fix" "-DGEMOCC_PYTHON=$py")
  fi
  build="$repo/build/$name"
  rm -rf "$build"; mkdir -p "$build"
  echo "interfaces: building $name"
  cmake -S "$src" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
        -DPython3_EXECUTABLE="$py" -DPYTHON_EXECUTABLE="$py" "${extra[@]}" > "$build/configure.log" 2>&1 \
    || { tail -40 "$build/configure.log"; echo "interfaces: configure of $name failed (log: $build/configure.log)"; exit 1; }
  cmake --build "$build" -j2 > "$build/build.log" 2>&1 \
    || { tail -40 "$build/build.log"; echo "interfaces: build of $name failed (log: $build/build.log)"; exit 1; }
  cmake --install "$build" > "$build/install.log" 2>&1
  "$py" -c "import $name.msg" || { echo "interfaces: $name installed but not importable"; exit 1; }
  echo "$sum" > "$stamp"
done
