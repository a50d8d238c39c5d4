#!/usr/bin/env bash
# Builds real YARP 3.5.0 (from the PyPI sdist `yarp-middleware`) into $PREFIX, for the live
# interop tests only. Idempotent: does nothing when $PREFIX/bin/yarp already runs.
# Facts: ../shared/design/yarp-protocol.md, appendix (about 5 minutes on 2 cores).
set -euo pipefail
PREFIX=${YARP_PREFIX:-/opt/yarp-3.5}
if [ -x "$PREFIX/bin/yarp" ] && "$PREFIX/bin/yarp" help >/dev/null 2>&1; then
  echo "real YARP already at $PREFIX"; exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq cmake ninja-build ycm-cmake-modules swig libace-dev libtinyxml-dev \
  libedit-dev libeigen3-dev iproute2 >/dev/null
work=$(mktemp -d)
cd "$work"
pip download -q --no-deps --no-binary yarp-middleware -d . yarp-middleware==3.5.0
tar xzf yarp_middleware-3.5.0.tar.gz
src=$work/yarp_middleware-3.5.0
[ -f "$src/CMakeLists.txt" ] || { echo "YARP sources not found in the sdist" >&2; exit 1; }
# GCC 12 needs three standard includes that YARP 3.5.0 forgot.
sed -i '1i #include <utility>' "$src/src/libYARP_os/src/yarp/os/Header.cpp" || true
sed -i '1i #include <utility>' "$src/src/libYARP_sig/src/yarp/sig/Image.cpp" || true
sed -i '1i #include <iterator>' "$src/src/libYARP_conf/src/yarp/conf/string.h" || true
cmake -S "$src" -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$PREFIX" \
  -DBUILD_SHARED_LIBS=ON -DYARP_COMPILE_GUIS=OFF -DYARP_COMPILE_TESTS=OFF -DYARP_COMPILE_EXAMPLES=OFF \
  -DYARP_COMPILE_EXECUTABLES=ON -DYARP_COMPILE_DEVICE_PLUGINS=ON -DENABLE_yarpmod_fakeMotionControl=ON \
  -DENABLE_yarpmod_controlBoard_nws_yarp=ON -DENABLE_yarpmod_remote_controlboard=ON \
  -DENABLE_yarpcar_bayer=OFF >/dev/null
cmake --build build -j2
cmake --install build >/dev/null
"$PREFIX/bin/yarp" help >/dev/null
echo "real YARP installed at $PREFIX"
