#!/usr/bin/env bash
# The lockstep closed loop over TCP against the same run's in-process loop:
# `wbc demo --json` rounds (gravity compensation on the simulated iCub; robot-interface in a
# child process, the controller here over loopback TCP; then the same controller with the
# simulator in-process), as a markdown table of ticks per second and their ratio.
# Usage: bash controllers/wbc/benches/lockstep.sh [rounds] [simulated seconds]
set -euo pipefail
cd "$(dirname "$0")/../../.."
rounds=${1:-3}
secs=${2:-3}
cargo build -q --release -p wbc
echo "| round | over TCP, ticks/s | loop p50 / p99 µs | in-process, ticks/s | loop p50 / p99 µs | TCP / in-process |"
echo "|---|---|---|---|---|---|"
for r in $(seq 1 "$rounds"); do
  ./target/release/wbc demo --duration "$secs" --json | python3 -c '
import json, sys
runs = [json.loads(l) for l in sys.stdin if l.strip()]
tcp, local = runs[0]["stats"], runs[1]["stats"]
print("| %s | %.0f | %.0f / %.0f | %.0f | %.0f / %.0f | %.2f |" % (sys.argv[1],
  tcp["ticks_per_second"], tcp["loop_p50_us"], tcp["loop_p99_us"],
  local["ticks_per_second"], local["loop_p50_us"], local["loop_p99_us"],
  tcp["ticks_per_second"] / local["ticks_per_second"]))' "$r"
done
