#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/ (libFuzzer, nightly toolchain; the project itself stays on stable)
# for S seconds each (default 600), or until N executions with --runs N, seeded from fuzz/seeds/<target>/
# (real files: frames, camera / layout / wrench TOML, protocol frames), and prints a table of executions,
# time, corpus size, coverage and crashes. Crashes land in fuzz/artifacts/<target>/; a crash found is fixed
# and kept as a regression test in the crate's tests.
#
#   scripts/fuzz.sh [--seconds S] [--runs N] [--target NAME]
set -euo pipefail
seconds=600
runs=""
only=""
while [[ $# -gt 0 ]]; do
    case $1 in
        --seconds) seconds=$2; shift 2 ;;
        --runs) runs=$2; shift 2 ;;
        --target) only=$2; shift 2 ;;
        *) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
    esac
done
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root/fuzz"
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "fuzz: installing cargo-fuzz (nightly)" >&2
    cargo +nightly install cargo-fuzz --locked
fi
# Outside the clone, as the stable build's target folder.
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-$HOME/.cache/fingereye-fuzz-target}"
mkdir -p logs corpus artifacts
printf '| target | executions | time (s) | corpus | coverage (edges) | features | crashes |\n|---|---|---|---|---|---|---|\n' > logs/table.md
status=0
for t in $(cargo +nightly fuzz list); do
    [[ -n $only && $t != "$only" ]] && continue
    mkdir -p "corpus/$t" "artifacts/$t"
    seeds=()
    [[ -d seeds/$t ]] && seeds=("seeds/$t")
    # Frames made outside the project (PNG, 640 × 480): the sensing target's seeds, read in place.
    [[ $t == sense_frame && -d $root/../shared/data/tags ]] && seeds+=("$root/../shared/data/tags")
    args=(-max_total_time="$seconds" -rss_limit_mb=2048 -timeout=20 -print_final_stats=1)
    [[ -n $runs ]] && args+=(-runs="$runs")
    t0=$(date +%s)
    set +e
    cargo +nightly fuzz run --release "$t" "corpus/$t" "${seeds[@]}" -- "${args[@]}" > "logs/$t.log" 2>&1
    rc=$?
    set -e
    wall=$(( $(date +%s) - t0 ))
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "logs/$t.log" | grep -o '[0-9]*$' | tail -n1)
    cov=$(grep -o 'cov: [0-9]*' "logs/$t.log" | tail -n1 | grep -o '[0-9]*')
    ft=$(grep -o 'ft: [0-9]*' "logs/$t.log" | tail -n1 | grep -o '[0-9]*')
    corp=$(find "corpus/$t" -type f | wc -l)
    crashes=$(find "artifacts/$t" -type f | wc -l)
    printf '| %s | %s | %s | %s | %s | %s | %s |\n' "$t" "${execs:-?}" "$wall" "$corp" "${cov:-?}" "${ft:-?}" "$crashes" | tee -a logs/table.md
    if [[ $rc -ne 0 ]]; then
        echo "fuzz: $t stopped with status $rc (see fuzz/logs/$t.log, fuzz/artifacts/$t/)" >&2
        status=1
    fi
done
cat logs/table.md
exit $status
