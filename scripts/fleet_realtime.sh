#!/usr/bin/env bash
# Realtime figures of `flotilla fleet` (docs/distributed.md, "Figures"): for a chain of N
# modules in coordinated DP at 100 Hz, one node process per module plus the world, all on this
# machine over loopback, the fraction of missed command deadlines and the latencies.
# Usage: scripts/fleet_realtime.sh [SECONDS] [N...]   (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-20}; shift || true
sizes=${*:-4 8 16 24 32}
bin=target/release/flotilla
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%4s %8s %8s %9s %9s %9s %9s\n' N ticks missed miss% cmd_p50us cmd_p99us rt_p99us
for n in $sizes; do
    cat > "$dir/chain_$n.ron" <<RON
(
    name: "rt_chain_$n",
    description: "$n modules in a chain, coordinated DP at 100 Hz (realtime capacity figure)",
    duration_s: $secs.0,
    dt_s: 0.01,
    seed: 1,
    fleet: Chain(count: $n, spacing_m: 2.1, origin: (x_m: 0.0, y_m: 0.0, yaw_deg: 0.0), start_offset: (x_m: 0.05, y_m: -0.05, yaw_deg: 1.0)),
    blend_s: 0.0,
    events: [(at_s: 0.0, action: Command((manoeuvre: "coordinated_dp")))],
    log: (every_n_steps: 100, max_modules: 3),
)
RON
    "$bin" fleet "$dir/chain_$n.ron" --realtime --out "$dir/out_$n" > "$dir/log_$n.txt" 2>&1 || true
    python3 - "$dir/out_$n/summary.json" "$n" <<'PY'
import json, sys
try:
    s = json.load(open(sys.argv[1]))
except Exception as e:
    print(f"{sys.argv[2]:>4} failed: {e}"); sys.exit(0)
d = s["distributed"]
ticks, missed = d["ticks"], d["missed_deadlines"]
n = int(sys.argv[2])
print(f"{n:>4} {ticks:>8} {missed:>8} {100*missed/max(1,ticks*n):>8.3f}% {d['cmd_latency']['p50_us']:>9.0f} {d['cmd_latency']['p99_us']:>9.0f} {d['round_trip']['p99_us']:>9.0f}")
PY
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
