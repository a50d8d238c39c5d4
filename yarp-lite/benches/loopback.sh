#!/usr/bin/env bash
# The yarp-lite loopback benchmarks behind docs/benchmarks.md: each case twice, back to back,
# each beside its own raw-TCP baseline measured in the same run. Prints a Markdown table.
#   bash yarp-lite/benches/loopback.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build -q --release -p yarp-lite
B=target/release/yarp-lite
cases=(
  "rpc"
  "stream"
  "stream --carrier fast_tcp"
  "stream --carrier udp --count 20000"
  "pingpong"
  "stream --blob --size 1048576"
  "rpc --blob --size 1048576 --count 500"
)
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
