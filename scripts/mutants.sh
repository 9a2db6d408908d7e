#!/usr/bin/env bash
# Mutation testing with cargo-mutants (`cargo install cargo-mutants`): every mutant of the named targets'
# code is built and tested; a mutant the tests do not catch ("missed") is a behaviour no test pins.
#
#   scripts/mutants.sh TARGET...                 whole targets (before a release)
#   scripts/mutants.sh --in-diff REF TARGET...   only the lines changed since git REF (for a change)
#   scripts/mutants.sh --shard K/N TARGET...     every N-th mutant starting at K (a long run in parts)
#
# TARGET: tags, sense, data (whole crates), dxl (fingereye-hw's dxl/packet.rs), xarm (fingereye-hw's
# xarm/ protocol, report, client and config; the fake controller is test equipment, not product).
#
# The mutants run in a git worktree beside the repository (so that ../shared resolves as in the
# checkout), at the working tree's state (committed or not), with its own target dir; the checkout itself
# is never touched. Results: $MUTANTS_OUT/<target>/mutants.out (default ~/.cache/fingereye-mutants);
# reruns skip the mutants already caught (--iterate), so a killed run resumes. Each target's summary line
# (caught / missed / timeout / unviable) is printed at the end; the missed list is mutants.out/missed.txt.
# Measured here (2 cores): one mutant of fingereye-hw costs about 25 s (incremental build of the crate and
# its test binaries, then the tests); see the README ("Mutation testing") for whole-target times.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
out_root="${MUTANTS_OUT:-$HOME/.cache/fingereye-mutants}"
tree="${MUTANTS_TREE:-$repo/../fingereye-mutants-tree}"
export CARGO_TARGET_DIR="${MUTANTS_TARGET_DIR:-$HOME/.cache/fingereye-mutants-target}"
# No incremental compilation: the release profile's incremental caches, reused across hundreds of mutated
# rebuilds, once left fingereye-data's test binaries failing to link ("undefined hidden symbol ...llvm.N"),
# which cargo-mutants counts as unviable — 101 mutants in a row, none of them really unbuildable.
export CARGO_INCREMENTAL=0

in_diff=""
shard=()
targets=()
while (($#)); do
    case "$1" in
        --in-diff) in_diff="$2"; shift 2 ;;
        --shard) shard=(--shard "$2"); shift 2 ;;
        -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
        *) targets+=("$1"); shift ;;
    esac
done
((${#targets[@]})) || { echo "mutants: name at least one target (tags, sense, data, dxl, xarm)" >&2; exit 2; }
command -v cargo-mutants >/dev/null || { echo "mutants: cargo-mutants is not installed (cargo install cargo-mutants)" >&2; exit 2; }

# The worktree at the working tree's state: `git stash create` records uncommitted changes as a commit
# without touching the checkout (empty output: the tree is clean, use HEAD).
state=$(git stash create)
state=${state:-$(git rev-parse HEAD)}
if [[ -d "$tree/.git" || -f "$tree/.git" ]]; then
    git -C "$tree" checkout --quiet --force --detach "$state"
    git -C "$tree" clean --quiet -fd
else
    git worktree add --quiet --force --detach "$tree" "$state"
fi
[[ -e "$tree/../shared" ]] || echo "mutants: warning: $tree/../shared is missing; the shared-data tests will fail" >&2

diff_args=()
if [[ -n "$in_diff" ]]; then
    mkdir -p "$out_root"
    git diff "$in_diff" "$state" > "$out_root/in-diff.patch"
    diff_args=(--in-diff "$out_root/in-diff.patch")
fi

summaries=()
for t in "${targets[@]}"; do
    case "$t" in
        tags) sel=(-p fingereye-tags); tests=() ;;
        sense) sel=(-p fingereye-sense); tests=() ;;
        data) sel=(-p fingereye-data); tests=() ;;
        dxl) sel=(-f crates/fingereye-hw/src/dxl/packet.rs)
             tests=(-- --lib --test dxl_pty --test leap --test fuzz_parsers --test grasp_on_fakes) ;;
        xarm) sel=(-f 'crates/fingereye-hw/src/xarm/*.rs' -e crates/fingereye-hw/src/xarm/fake.rs)
              tests=(-- --lib --test xarm --test xarm_scripted --test xarm_vendor_frames --test fuzz_parsers) ;;
        *) echo "mutants: unknown target '$t' (tags, sense, data, dxl, xarm)" >&2; exit 2 ;;
    esac
    mkdir -p "$out_root/$t"
    start=$(date +%s)
    echo "mutants: $t (${sel[*]}) in $tree"
    # Exit status 2 means "some mutants were missed", which is a result here, not a failure.
    (cd "$tree" && cargo mutants --in-place --iterate --profile release --no-shuffle --output "$out_root/$t" \
        "${sel[@]}" "${diff_args[@]}" "${shard[@]}" "${tests[@]}") || { rc=$?; [[ $rc == 2 || $rc == 3 ]]; }
    o="$out_root/$t/mutants.out"
    count() { [[ -f "$o/$1.txt" ]] && wc -l < "$o/$1.txt" || echo 0; }
    summaries+=("$t: caught $(count caught) · missed $(count missed) · timeout $(count timeout) · unviable $(count unviable) · $(( $(date +%s) - start )) s (this run; missed list: $o/missed.txt)")
done
git -C "$tree" checkout --quiet --force "$state"
printf 'mutants: %s\n' "${summaries[@]}"
