#!/usr/bin/env bash
# Are two builds' outputs byte-identical? Runs every shipped scenario (examples/scenarios/*.ron;
# chain_10000 only with ALL=1, it takes minutes) with both binaries at 1 and 2 threads
# (`flotilla run SCENARIO --out DIR --threads T --html`) and compares every file they write:
# log.csv, trace.ron, the SVGs, replay.json and replay.html byte for byte, summary.json byte for
# byte but its two wall-clock fields (`wall_s`, `real_time_factor`). Also checks that 1 and 2
# threads agree. Exit 0 only if nothing differs.
# Usage: scripts/outputs_identical.sh BEFORE_BIN AFTER_BIN
#   e.g. git worktree of the old commit, `cargo build --bin flotilla` in each, then
#   scripts/outputs_identical.sh ../old/target/debug/flotilla target/debug/flotilla
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 2 ] || { echo "usage: $0 BEFORE_BIN AFTER_BIN" >&2; exit 2; }
before=$1; after=$2
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
strip() { sed -E 's/"(wall_s|real_time_factor)": ?[0-9.eE+-]+/"\1":X/g' "$1"; }
differ=0; files=0
same() { # same A B: byte-identical, or for summary.json / replay.* but wall time
    files=$((files + 1))
    case $1 in
    */summary.json | */replay.json | */replay.html) cmp -s <(strip "$1") <(strip "$2") ;;
    *) cmp -s "$1" "$2" ;;
    esac
}
for s in examples/scenarios/*.ron; do
    name=$(basename "$s" .ron)
    if [ "$name" = chain_10000 ] && [ "${ALL:-0}" != 1 ]; then continue; fi
    for t in 1 2; do
        for tag in before after; do
            bin=$before; [ $tag = after ] && bin=$after
            "$bin" run "$s" --out "$dir/$tag/$name-t$t" --threads "$t" --html >/dev/null 2>"$dir/err" ||
                { echo "FAIL: $tag $name at $t threads:"; cat "$dir/err"; exit 1; }
        done
        for f in $(cd "$dir/before/$name-t$t" && find . -type f | sort); do
            if ! same "$dir/before/$name-t$t/$f" "$dir/after/$name-t$t/$f"; then
                echo "differs: $name, $t thread(s): $f"; differ=$((differ + 1))
            fi
        done
        [ -z "$(cd "$dir/after/$name-t$t" && find . -type f | sort | comm -13 <(cd "$dir/before/$name-t$t" && find . -type f | sort) -)" ] ||
            { echo "differs: $name, $t thread(s): files only after"; differ=$((differ + 1)); }
    done
    for f in log.csv trace.ron; do
        cmp -s "$dir/after/$name-t1/$f" "$dir/after/$name-t2/$f" ||
            { echo "differs: $name after, 1 vs 2 threads: $f"; differ=$((differ + 1)); }
    done
done
echo "$files files compared, $differ differ"
[ "$differ" = 0 ]
