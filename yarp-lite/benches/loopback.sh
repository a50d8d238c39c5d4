#!/usr/bin/env bash
# The yarp-lite loopback benchmarks behind docs/benchmarks.md: each case twice, back to back,
# each beside its own raw-TCP baseline measured in the same run. Prints a Markdown table.
# Where a real YARP is installed (.ci/build-real-yarp.sh; $YARP_PREFIX, default /opt/yarp-3.5)
# and g++ exists, a second table puts real YARP's C++ API (benches/real_yarp/bench.cpp) beside
# yarp-lite, each case run back to back, on one yarp-lite name server.
#   bash yarp-lite/benches/loopback.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build -q --release -p yarp-lite
B=target/release/yarp-lite
# shellcheck source=yarp-lite/benches/cases.sh
source yarp-lite/benches/cases.sh
{
  for c in "${cases[@]}"; do
    for _ in 1 2; do
      # shellcheck disable=SC2086
      printf '%s\t%s\n' "$c" "$($B bench $c --json)"
    done
  done
} | python3 -c '
import json, sys
print("| `yarp-lite bench ...` | p50 µs | p99 µs | msg/s | GB/s | lost | baseline p50 µs | baseline msg/s | vs baseline |")
print("|---|---|---|---|---|---|---|---|---|")
for line in sys.stdin:
    case, js = line.rstrip("\n").split("\t", 1)
    d = json.loads(js)
    if d["baseline_p50_us"] > 0:
        ratio = "%.2f× the baseline" % (d["p50_us"] / d["baseline_p50_us"])
    else:
        ratio = "%.2f of raw" % (d["msgs_per_s"] / d["baseline_msgs_per_s"])
    f = lambda x, p=1: ("%.*f" % (p, x)) if x else "-"
    print("| `%s` | %s | %s | %.0f | %.2f | %d | %s | %s | %s |" % (case, f(d["p50_us"]), f(d["p99_us"]), d["msgs_per_s"],
          d["bytes_per_s"] / 1e9, d["dropped"], f(d["baseline_p50_us"]), f(d["baseline_msgs_per_s"], 0), ratio))
'

PREFIX=${YARP_PREFIX:-/opt/yarp-3.5}
if [ ! -f "$PREFIX/include/yarp/os/Port.h" ] || ! command -v g++ >/dev/null; then
  echo
  echo "(no real YARP at $PREFIX or no g++: the comparison with real YARP is skipped)"
  exit 0
fi
YB=target/yarp_bench
g++ -O2 -std=c++17 yarp-lite/benches/real_yarp/bench.cpp -I"$PREFIX/include" -L"$PREFIX/lib" \
  -lYARP_os -lYARP_init -Wl,-rpath,"$PREFIX/lib" -o "$YB"
conf=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
echo "127.0.0.1 $port yarp" >"$conf/yarp.conf"
$B server --ip 127.0.0.1 --socket "$port" >/dev/null 2>&1 &
ns=$!
trap 'kill $ns 2>/dev/null; rm -rf "$conf"' EXIT
sleep 0.5
# YARP logs to stdout: only its JSON line is kept.
# yarp-lite case | real YARP case (mode carrier count size) | the figure compared.
# Our shm is compared with YARP's own shared-memory carrier, shmem (a different protocol).
pairs=(
  "rpc|rpc tcp 10000 23|p50_us"
  "stream --count 20000|stream tcp 20000 23|msgs_per_s"
  "stream --carrier fast_tcp --count 20000|stream fast_tcp 20000 23|msgs_per_s"
  "stream --blob --size 1048576 --count 1000|blob tcp 1000 1048576|bytes_per_s"
  "stream --blob --size 1048576 --carrier fast_tcp --count 1000|blob fast_tcp 1000 1048576|bytes_per_s"
  "stream --blob --size 1048576 --carrier shm --count 1000|blob shmem 1000 1048576|bytes_per_s"
)
echo
{
  for p in "${pairs[@]}"; do
    IFS="|" read -r ours theirs key <<<"$p"
    for _ in 1 2; do
      # shellcheck disable=SC2086
      a=$($B bench $ours --json)
      # shellcheck disable=SC2086
      # YARP_DATA_DIRS: where real YARP finds its carrier plugins (shmem).
      b=$(YARP_CONFIG_HOME=$conf YARP_DATA_DIRS="$PREFIX/share/yarp" YARP_COLORED_OUTPUT=0 "$YB" $theirs 2>/dev/null | grep '^{')
      printf '%s\t%s\t%s\t%s\n' "$ours" "$key" "$a" "$b"
    done
  done
} | python3 -c '
import json, sys
print("| `yarp-lite bench ...` | figure | yarp-lite | real YARP 3.5 (C++), same run | yarp-lite vs YARP |")
print("|---|---|---|---|---|")
for line in sys.stdin:
    case, key, a, b = line.rstrip("\n").split("\t", 3)
    x, y = json.loads(a)[key], json.loads(b)[key]
    if key == "p50_us":
        fig, fx, fy, r = "p50 µs", "%.1f" % x, "%.1f" % y, "%.1f× faster" % (y / x)
    elif key == "bytes_per_s":
        fig, fx, fy, r = "GB/s", "%.2f" % (x / 1e9), "%.2f" % (y / 1e9), "%.2f×" % (x / y)
    else:
        fig, fx, fy, r = "msg/s", "%.0f" % x, "%.0f" % y, "%.1f×" % (x / y)
    print("| `%s` | %s | %s | %s | %s |" % (case, fig, fx, fy, r))
'
