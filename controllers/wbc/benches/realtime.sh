#!/usr/bin/env bash
# Real time, interleaved: `rounds` rounds of, one after the other, what the machine allows
# (robot-interface --probe-stalls), the simulator alone at 1 kHz (wbc sim --realtime: the
# same gravity compensation through the WBI in-process), robot-interface serving it at 1 kHz with
# no client (wbc bench-realtime --server-only), and with gravity compensation over TCP in
# another process following its ticks (wbc bench-realtime), `secs` seconds each. A late tick
# whose own CPU time was under a period is a stall (the thread was kept off the CPU). This VM's stalls come and go by the
# minute, so only rounds close in time compare. Prints a markdown table: late ticks of each,
# and how many ticks late the commands over TCP were applied.
# Usage: bash controllers/wbc/benches/realtime.sh [rounds] [seconds]
set -euo pipefail
cd "$(dirname "$0")/../../.."
rounds=${1:-6}
secs=${2:-10}
cargo build -q --release -p robot-interface -p wbc
out=$(mktemp)
trap 'rm -f "$out"' EXIT
for r in $(seq 1 "$rounds"); do
  echo "{\"round\": $r, \"probe\": $(./target/release/robot-interface --probe-stalls "$secs" --json)}" >> "$out"
  echo "{\"round\": $r, \"sim\": $(./target/release/wbc sim --realtime --duration "$secs" --json)}" >> "$out"
  echo "{\"round\": $r, \"alone\": $(./target/release/wbc bench-realtime --duration "$secs" --server-only --json)}" >> "$out"
  echo "{\"round\": $r, \"tcp\": $(./target/release/wbc bench-realtime --duration "$secs" --json)}" >> "$out"
done
python3 - "$out" "$secs" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
secs = float(sys.argv[2])
by = {}
for r in rows:
    by.setdefault(r["round"], {}).update({k: v for k, v in r.items() if k != "round"})
print("| round | machine stalls > 1 ms | wbc sim --realtime: late (stalls) of steps | robot-interface alone: late (stalls) of ticks | robot-interface + TCP controller: late (stalls) of ticks | commands on time / 1 late / ≥ 2 late | server's own work per tick with TCP, mean / max µs |")
print("|---|---|---|---|---|---|---|")
omax, omean = 0.0, []
keys = ["probe", "sim", "sim_stalls", "sim_steps", "alone", "alone_stalls", "alone_ticks", "tcp", "tcp_stalls", "tcp_ticks", "on_time", "one", "more"]
tot = dict.fromkeys(keys, 0)
for k in sorted(by):
    p, s, a, t = by[k]["probe"], by[k]["sim"], by[k]["alone"]["server"], by[k]["tcp"]["server"]
    lat = t["command_lateness"]
    row = dict(zip(keys, [p["stalls_over_1ms"], s["stats"]["deadline_misses"], s["stats"]["deadline_stalls"], s["stats"]["ticks"],
                          a["late_ticks"], a["late_stalls"], a["ticks"], t["late_ticks"], t["late_stalls"], t["ticks"],
                          lat[0], lat[1], sum(lat[2:])]))
    for x in keys:
        tot[x] += row[x]
    fmt = lambda r: (f'| {{}} | {r["probe"]} | {r["sim"]} ({r["sim_stalls"]}) of {r["sim_steps"]} | {r["alone"]} ({r["alone_stalls"]}) of {r["alone_ticks"]} '
                     f'| {r["tcp"]} ({r["tcp_stalls"]}) of {r["tcp_ticks"]} | {r["on_time"]} / {r["one"]} / {r["more"]} |')
    print(fmt(row).format(k) + f' {t["overhead_mean_us"]:.1f} / {t["overhead_max_us"]:.0f} |')
    omax = max(omax, t["overhead_max_us"])
    omean.append(t["overhead_mean_us"])
print(fmt(tot).format("all") + f' {100 * tot["on_time"] / max(tot["on_time"] + tot["one"] + tot["more"], 1):.2f} % on time | {sum(omean) / len(omean):.1f} / {omax:.0f} |')
PY
