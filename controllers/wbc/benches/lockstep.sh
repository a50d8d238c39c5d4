#!/usr/bin/env bash
# The lockstep closed loop over TCP against the same run's in-process loop, interleaved:
# `wbc bench-lockstep` runs gravity compensation on the simulated iCub in two robot-interface
# child processes (one stepped with the stepWithCommands exchange, one with YARP's standard
# streams barrier) and in-process, `ticks` ticks on each in turn, `rounds` times (this VM's
# speed drifts by tens of per cent within a minute: only same-moment ratios mean anything),
# and prints a markdown table of ticks per second, loop medians and the ratios.
# Usage: bash controllers/wbc/benches/lockstep.sh [rounds] [ticks per robot per round]
set -euo pipefail
cd "$(dirname "$0")/../../.."
rounds=${1:-10}
ticks=${2:-500}
cargo build -q --release -p wbc
./target/release/wbc bench-lockstep --rounds "$rounds" --ticks "$ticks"
