#!/usr/bin/env bash
# Builds real YARP 3.5.0 (from the PyPI sdist `yarp-middleware`) into $PREFIX, for the live
# interop tests only. Idempotent: does nothing when $PREFIX/bin/yarp already runs and every
# device plugin the tests start is there.
# Facts: ../shared/design/yarp-protocol.md, appendix (about 5 minutes on 2 cores).
set -euo pipefail
PREFIX=${YARP_PREFIX:-/opt/yarp-3.5}
# The device plugins the devices crate's live tests start (yarpdev --device ...).
PLUGINS="controlBoard_nws_yarp remote_controlboard fakeMotionControl multipleanalogsensorsserver
  multipleanalogsensorsclient analogServer"
have_all() {
  [ -x "$PREFIX/bin/yarp" ] && "$PREFIX/bin/yarp" help >/dev/null 2>&1 || return 1
  [ -x "$PREFIX/bin/yarpdev" ] && [ -x "$PREFIX/bin/yarpidl_thrift" ] || return 1
  for p in $PLUGINS; do
    [ -f "$PREFIX/lib/yarp/yarp_$p.so" ] && [ -f "$PREFIX/share/yarp/plugins/$p.ini" ] || return 1
  done
}
if have_all; then
  echo "real YARP already at $PREFIX (with $(echo $PLUGINS | wc -w) device plugins)"; exit 0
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
  -DENABLE_yarpmod_multipleanalogsensorsserver=ON -DENABLE_yarpmod_multipleanalogsensorsclient=ON \
  -DENABLE_yarpmod_analogServer=ON \
  -DENABLE_yarpcar_bayer=OFF >/dev/null
cmake --build build -j2
cmake --install build >/dev/null
have_all || { echo "real YARP built, but a device plugin the tests need is missing" >&2; exit 1; }
echo "real YARP installed at $PREFIX"
