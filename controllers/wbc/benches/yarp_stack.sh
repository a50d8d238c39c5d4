#!/usr/bin/env bash
# The lockstep loop over real YARP 3.5's stack against ours, same server, same run,
# interleaved: one robot-interface process serving the simulated iCub (icub-sim.toml, its own
# name server on loopback), then, `rounds` times, three clients one after the other, each for
# `ticks` ticks of the same work (read the all_joints encoders of the tick stepped to, stream
# position-direct references holding the posture, step one tick):
#   - real YARP: remote_controlboard + RpcClient (benches/yarp_stack/main.cpp, built here
#     against the YARP of .ci/build-real-yarp.sh);
#   - ours with YARP's standard barrier (`wbc bench-stack --barrier streams`);
#   - ours with the stepWithCommands exchange (`wbc bench-stack --barrier exchange`).
# Prints a markdown table of ticks per second and loop medians, and their medians.
# Usage: bash controllers/wbc/benches/yarp_stack.sh [rounds] [ticks]
set -euo pipefail
cd "$(dirname "$0")/../../.."
rounds=${1:-5}
ticks=${2:-1000}
yarp=${YARP_PREFIX:-/opt/yarp-3.5}
if [ ! -x "$yarp/bin/yarp" ] || ! command -v g++ >/dev/null; then
  echo "SKIPPED: needs real YARP at $yarp (bash .ci/build-real-yarp.sh) and g++" >&2
  exit 1
fi
cargo build -q --release -p wbc
work=$(mktemp -d)
pids=()
cleanup() {
  # The server first (it unregisters its ports), then the name server.
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    kill "${pids[$i]}" 2>/dev/null || true
    wait "${pids[$i]}" 2>/dev/null || true
  done
  rm -rf "$work"
}
trap cleanup EXIT
g++ -std=c++14 -O2 -o "$work/yarp_stack" controllers/wbc/benches/yarp_stack/main.cpp \
  -I"$yarp/include" -L"$yarp/lib" -Wl,-rpath,"$yarp/lib" -lYARP_dev -lYARP_os -lYARP_init -lYARP_sig
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
./target/release/wbc name-server --listen "127.0.0.1:$port" 2>/dev/null &
pids+=($!)
mkdir -p "$work/conf"
echo "127.0.0.1 $port yarp" > "$work/conf/yarp.conf"
export YARP_CONFIG_HOME="$work/conf" YARP_DATA_DIRS="$yarp/share/yarp" YARP_COLORED_OUTPUT=0
unset YARP_NAMESPACE
sed "s|^\[network\]|[network]\nname_server = \"127.0.0.1:$port\"|" devices/robot-interface/icub-sim.toml > "$work/icub-sim.toml"
RUST_LOG=error ./target/release/wbc serve --config "$work/icub-sim.toml" >/dev/null &
pids+=($!)
for _ in $(seq 1 300); do
  "$yarp/bin/yarp" exists /clock/rpc >/dev/null 2>&1 && break
  sleep 0.2
done
"$yarp/bin/yarp" exists /clock/rpc >/dev/null 2>&1 || { echo "the server did not come up" >&2; exit 1; }
: > "$work/runs.jsonl"
# Each client prints one JSON line (YARP's own log lines are not JSON and are dropped).
run() { "$@" 2>"$work/last.err" | grep '^{' | sed "s/^{/{\"round\": $r, /" >> "$work/runs.jsonl" || { cat "$work/last.err" >&2; exit 1; }; }
for r in $(seq 1 "$rounds"); do
  run "$work/yarp_stack" "$ticks"
  run ./target/release/wbc bench-stack --ticks "$ticks" --barrier streams
  run ./target/release/wbc bench-stack --ticks "$ticks" --barrier exchange
done
python3 - "$work/runs.jsonl" <<'PY'
import json, statistics, sys
runs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
stacks = []
for r in runs:
    if r["stack"] not in stacks:
        stacks.append(r["stack"])
yarp = stacks[0]
print("| round | " + " | ".join(f"{s}: ticks/s (p50 µs)" for s in stacks) + " | ours (exchange) / YARP | ours (standard) / YARP |")
print("|---" * (len(stacks) + 3) + "|")
rounds = sorted({r["round"] for r in runs})
by = {(r["round"], r["stack"]): r for r in runs}
ratios = {s: [] for s in stacks}
for k in rounds:
    cells, tps = [], {}
    for s in stacks:
        r = by.get((k, s))
        tps[s] = r["ticks_per_second"] if r else float("nan")
        cells.append(f'{r["ticks_per_second"]:.0f} ({r["loop_p50_us"]:.0f})' if r else "failed")
    for s in stacks:
        ratios[s].append(tps[s] / tps[yarp])
    print(f"| {k} | " + " | ".join(cells) + f" | {tps[stacks[2]] / tps[yarp]:.2f} | {tps[stacks[1]] / tps[yarp]:.2f} |")
med = lambda s, key: statistics.median(by[(k, s)][key] for k in rounds if (k, s) in by)
print("| median | " + " | ".join(f"{med(s, 'ticks_per_second'):.0f} ({med(s, 'loop_p50_us'):.0f})" for s in stacks)
      + f" | {statistics.median(ratios[stacks[2]]):.2f} | {statistics.median(ratios[stacks[1]]):.2f} |")
PY
