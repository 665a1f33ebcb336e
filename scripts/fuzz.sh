#!/usr/bin/env bash
# Fuzzes lams's parsers (fuzz/, one target per surface; docs/fuzzing.md): builds the targets
# with cargo-fuzz (libFuzzer, coverage-guided, `--sanitizer none` so stable Rust builds it),
# replays every input that once crashed a target (fuzz/regressions/TARGET), then fuzzes each
# target for a while from its seeds (fuzz/seeds/TARGET, taken from the tests' real frames,
# replies and files) and the corpus grown by earlier runs (fuzz/corpus/TARGET, not committed).
# Prints a table: per target the seconds, executions, coverage, corpus and crashes. A crash
# leaves its input in fuzz/artifacts/TARGET and makes the script fail.
#
#   scripts/fuzz.sh                     every target, 60 s each
#   scripts/fuzz.sh --seconds 600 T...  the named targets, 10 minutes each
#   scripts/fuzz.sh --ci                every target, 10 s each (CI)
#   scripts/fuzz.sh --list              the targets
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=60
targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds="$2"; shift 2 ;;
    --ci) seconds=10; shift ;;
    --list) sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | grep -v '^lams-fuzz$'; exit 0 ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(bash "$0" --list)
fi
# cargo-fuzz, pinned; installed from the registry on a machine that lacks it.
want=0.13.2
if ! cargo fuzz --version 2>/dev/null | grep -q "$want"; then
  echo "fuzz: installing cargo-fuzz $want"
  cargo install --locked cargo-fuzz --version "$want"
fi
# -a: debug assertions and overflow checks on, so arithmetic on a hostile length fails loudly.
flags=(-s none -a --fuzz-dir fuzz)
cargo fuzz build "${flags[@]}"
logs="$(mktemp -d)"
trap 'rm -rf "$logs"' EXIT
failed=0
printf '%-22s %6s %12s %10s %8s %8s %8s\n' target seconds executions exec/s coverage corpus crashes
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t" "fuzz/seeds/$t"
  crashes=0
  # Every input that once crashed this target must pass now.
  if compgen -G "fuzz/regressions/$t/*" >/dev/null; then
    if ! cargo fuzz run "${flags[@]}" "$t" fuzz/regressions/"$t"/* -- -timeout=5 \
      >"$logs/$t.regressions" 2>&1; then
      echo "fuzz: $t fails on an input of fuzz/regressions/$t:" >&2
      tail -n 30 "$logs/$t.regressions" >&2
      crashes=$((crashes + 1))
    fi
  fi
  # -timeout: an input that takes 5 s is a hang; -rss_limit_mb: memory that grows beyond 2 GB
  # is a leak or an unbounded buffer; -max_len: inputs up to 256 KiB (every limit is below).
  if ! cargo fuzz run "${flags[@]}" "$t" "fuzz/corpus/$t" "fuzz/seeds/$t" -- \
    -max_total_time="$seconds" -timeout=5 -rss_limit_mb=2048 -max_len=262144 \
    -print_final_stats=1 -artifact_prefix="fuzz/artifacts/$t/" >"$logs/$t.log" 2>&1; then
    echo "fuzz: $t crashed; its input is in fuzz/artifacts/$t:" >&2
    grep -v '^#' "$logs/$t.log" | tail -n 40 >&2
    crashes=$((crashes + 1))
  fi
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$logs/$t.log" | tail -n1)
  speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$logs/$t.log" | tail -n1)
  cov=$(grep -o 'cov: [0-9]*' "$logs/$t.log" | tail -n1 | cut -d' ' -f2)
  corp=$(grep -o 'corp: [0-9]*' "$logs/$t.log" | tail -n1 | cut -d' ' -f2)
  printf '%-22s %6s %12s %10s %8s %8s %8s\n' "$t" "$seconds" "${runs:-?}" "${speed:-?}" \
    "${cov:-?}" "${corp:-?}" "$crashes"
  [ "$crashes" -eq 0 ] || failed=1
done
exit "$failed"
