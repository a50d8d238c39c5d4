#!/usr/bin/env bash
# Interleaved A/B of `yarp-lite bench` between an older commit (A) and the work tree (B):
# every case runs ROUNDS times for each, alternating A and B, so that the machine's drift
# hits both alike. Prints a Markdown table of the medians and B/A.
#   bash yarp-lite/benches/ab.sh <commit-A> [rounds, default 3]
# A is built from a git worktree of <commit-A> under target/ab/, with its own target dir.
set -euo pipefail
cd "$(dirname "$0")/../.."
A_REV=${1:?usage: ab.sh <commit-A> [rounds]}
ROUNDS=${2:-3}
root=$PWD
wt=$root/target/ab/tree-$A_REV
if [ ! -d "$wt" ]; then
  git worktree add -f --detach "$wt" "$A_REV" >/dev/null
fi
(cd "$wt" && CARGO_TARGET_DIR=$root/target/ab/target cargo build -q --release -p yarp-lite --bin yarp-lite)
cargo build -q --release -p yarp-lite --bin yarp-lite
A=$root/target/ab/target/release/yarp-lite
B=$root/target/release/yarp-lite
# shellcheck source=yarp-lite/benches/cases.sh
source yarp-lite/benches/cases.sh
{
  for r in $(seq "$ROUNDS"); do
    for c in "${cases[@]}"; do
      for side in A B; do
        bin=$A
        [ "$side" = B ] && bin=$B
        # shellcheck disable=SC2086
        printf '%s\t%s\t%s\n' "$side" "$c" "$($bin bench $c --json)"
      done
    done
  done
} | python3 -c '
import json, statistics, sys
runs = {}
order = []
for line in sys.stdin:
    side, case, js = line.rstrip("\n").split("\t", 2)
    if case not in order:
        order.append(case)
    runs.setdefault((case, side), []).append(json.loads(js))
print("| `yarp-lite bench ...` | metric | A median | B median | B / A | A runs | B runs |")
print("|---|---|---|---|---|---|---|")
for case in order:
    a, b = runs[(case, "A")], runs[(case, "B")]
    # Latency cases by their median round trip, the others by their rate.
    if a[0]["p50_us"] > 0:
        key, unit, better = "p50_us", "p50 µs", "lower"
    elif "--blob" in case:
        key, unit, better = "bytes_per_s", "GB/s", "higher"
    else:
        key, unit, better = "msgs_per_s", "msg/s", "higher"
    scale = 1e-9 if key == "bytes_per_s" else 1.0
    va = [d[key] * scale for d in a]
    vb = [d[key] * scale for d in b]
    ma, mb = statistics.median(va), statistics.median(vb)
    fmt = (lambda x: "%.2f" % x) if key != "msgs_per_s" else (lambda x: "%.0f" % x)
    print("| `%s` | %s (%s is better) | %s | %s | %.2f | %s | %s |" % (case, unit, better, fmt(ma), fmt(mb), mb / ma,
          " ".join(fmt(x) for x in va), " ".join(fmt(x) for x in vb)))
'
