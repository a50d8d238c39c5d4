#!/usr/bin/env bash
# Real time, same minute: what the machine allows (icub-sim --probe-stalls), the simulator
# alone at 1 kHz (icub-sim --realtime: the same gravity compensation through the WBI in-process), and the simulator
# served by robot-interface at 1 kHz with gravity compensation over TCP in another process
# following its ticks (wbc bench-realtime): late ticks of each, and how many ticks late the
# commands over TCP were applied.
# Usage: bash controllers/wbc/benches/realtime.sh [seconds]
set -euo pipefail
cd "$(dirname "$0")/../../.."
secs=${1:-60}
cargo build -q --release -p sim-device -p wbc
echo "== icub-sim --probe-stalls $secs"
./target/release/icub-sim --probe-stalls "$secs" --json
echo "== icub-sim --realtime --duration $secs"
./target/release/icub-sim --realtime --duration "$secs" --json
echo "== wbc bench-realtime --duration $secs"
./target/release/wbc bench-realtime --duration "$secs"
