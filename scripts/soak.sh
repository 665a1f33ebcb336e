#!/usr/bin/env bash
# A whole study in real time, under faults (docs/soak.md): `lams study run --headless` for a
# simulated participant driving through the input seam (--input sim), the simulated arm, and
# the mock LLM (examples/mock_llm.rs) failing on a schedule; meanwhile consoles attach, detach
# and send malformed frames (scripts/soak_console.py), and the study is killed with SIGKILL at
# seeded random moments and resumed by the same command until it completes. Then every check of
# scripts/soak_check.py runs and its report is printed (and kept in the output folder).
#
#   scripts/soak.sh [--short|--full] [--seed N] [--out DIR]
#
# --short (the default, for CI): one task, one trial per method, a few faults, one kill.
# --full: the study's 24 trials (2 tasks x 3 trials x 4 methods), every fault, six kills.
# --out: a fresh (empty or new) folder for everything (default: a new one under /tmp).
# LAMS_BIN and MOCK_LLM_BIN name built binaries; without them both are built (debug).
# Exits non-zero if a check failed.
set -euo pipefail

variant=short
seed=1
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --short) variant=short ;;
        --full) variant=full ;;
        --seed) seed="$2"; shift ;;
        --out) out="$2"; shift ;;
        -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
        *) echo "soak.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${LAMS_BIN:-}" ] || [ -z "${MOCK_LLM_BIN:-}" ]; then
    (cd "$root" && cargo build -q --bin lams --example mock_llm)
    target=${CARGO_TARGET_DIR:-$root/target}
    LAMS_BIN=${LAMS_BIN:-$target/debug/lams}
    MOCK_LLM_BIN=${MOCK_LLM_BIN:-$target/debug/examples/mock_llm}
fi

methods=lams,static-llm,heuristic,grouped
faults=slow,500,429,503,reset,garbage,down
case "$variant" in
    short)
        tasks=water-pouring; trials=1; kills=1
        fault_rate=0.35; down_at=45; down_for=20
        # The kill lands in the first trial.
        kill_window="20 60"
        ;;
    full)
        tasks=water-pouring,book-storage; trials=3; kills=6
        fault_rate=0.2; down_at=400; down_for=60
        kill_window="30 300"
        ;;
esac

out=${out:-$(mktemp -d /tmp/lams-soak.XXXXXX)}
mkdir -p "$out"
if [ -n "$(ls -A "$out")" ]; then
    echo "soak.sh: $out is not empty; give a fresh folder" >&2
    exit 2
fi
out=$(cd "$out" && pwd)
home=$out/home
logs=$out/logs
mkdir -p "$home/config" "$home/data" "$home/state" "$home/run"
chmod 700 "$home/run"
socket=$home/run/lams/lams.sock
state=$out/snapshots.json
check=(python3 "$root/scripts/soak_check.py")

port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
echo "soak ($variant, seed $seed): everything goes to $out"

pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    [ -f "$out/study.pid" ] && kill -KILL "$(cat "$out/study.pid")" 2>/dev/null || true
}
trap cleanup EXIT

"$MOCK_LLM_BIN" --port "$port" --seed "$seed" --fault-rate "$fault_rate" \
    --down-at "$down_at" --down-for "$down_for" --record "$out/llm-faults.jsonl" \
    >"$out/mock-llm.log" 2>&1 &
pids+=($!)
for _ in $(seq 50); do
    grep -q listening "$out/mock-llm.log" 2>/dev/null && break
    sleep 0.1
done

python3 "$root/scripts/soak_console.py" "$socket" "$out/consoles.json" --seed "$seed" \
    >"$out/consoles.log" 2>&1 &
console_pid=$!
pids+=($console_pid)

t0=$(date +%s.%N)
elapsed() { python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$t0" "$(date +%s.%N)"; }

# Resident memory of whichever study process runs, every 2 s: "seconds pid kB".
(
    while true; do
        if [ -f "$out/study.pid" ]; then
            p=$(cat "$out/study.pid")
            kb=$(awk '/^VmRSS/{print $2}' "/proc/$p/status" 2>/dev/null || true)
            [ -n "$kb" ] && echo "$(elapsed) $p $kb" >>"$out/rss.txt"
        fi
        sleep 2
    done
) &
pids+=($!)

# The kills' moments, seeded: seconds into the run each kill ends.
read -r -a kill_after <<<"$(python3 -c "
import random, sys
r = random.Random(int(sys.argv[1]))
lo, hi = map(float, sys.argv[3].split())
print(' '.join(f'{r.uniform(lo, hi):.1f}' for _ in range(int(sys.argv[2]))))
" "$seed" "$kills" "$kill_window")"

study=(env -i PATH="$PATH" HOME="$home" XDG_CONFIG_HOME="$home/config"
    XDG_DATA_HOME="$home/data" XDG_STATE_HOME="$home/state" XDG_RUNTIME_DIR="$home/run"
    RUST_LOG=info
    "$LAMS_BIN" study run --participant P01 --participants 4 --methods "$methods"
    --trials "$trials" --tasks "$tasks" --log-dir "$logs" --headless --input sim
    --sim-seed "$seed" --auto-start 1 --auto-end 1
    --llm-url "http://127.0.0.1:$port/v1" --model mock)
printf '%q ' "${study[@]}" >"$out/command.txt"
echo >>"$out/command.txt"

killed=0
run=0
failures=0
pauses=0
limit=1800
[ "$variant" = full ] && limit=14400
complete=no
while [ "$complete" = no ]; do
    run=$((run + 1))
    "${study[@]}" >"$out/study-$run.log" 2>&1 &
    pid=$!
    echo "$pid" >"$out/study.pid"
    started=$(date +%s.%N)
    if [ "$killed" -lt "$kills" ]; then
        after=${kill_after[$killed]}
        while kill -0 "$pid" 2>/dev/null; do
            if python3 -c "import sys; sys.exit(0 if float(sys.argv[2]) - float(sys.argv[1]) >= float(sys.argv[3]) else 1)" \
                "$started" "$(date +%s.%N)" "$after"; then
                kill -KILL "$pid" 2>/dev/null || true
                killed=$((killed + 1))
                echo "{\"at_s\": $(elapsed), \"run\": $run, \"after_s\": $after, \"pid\": $pid}" >>"$out/kills.jsonl"
                echo "  run $run: SIGKILL after ${after} s"
                break
            fi
            sleep 0.5
        done
    fi
    rc=0
    # (Its stderr: bash's own "Killed" line for the job killed above.)
    wait "$pid" 2>/dev/null || rc=$?
    rm -f "$out/study.pid"
    "${check[@]}" snapshot --logs "$logs" --data "$home/data" --state "$state"
    if grep -q "every trial of the study is settled" "$out/study-$run.log"; then
        complete=yes
    elif [ "$rc" -eq 137 ]; then
        :
    elif [ "$rc" -ne 0 ]; then
        failures=$((failures + 1))
        echo "  run $run ended with status $rc: $(tail -3 "$out/study-$run.log" | tr '\n' ' ')"
        [ "$failures" -ge 3 ] && break
        sleep 2
    else
        pauses=$((pauses + 1))
        echo "  run $run paused: $(grep '^lams:' "$out/study-$run.log" | tail -1)"
        sleep 3
    fi
    if python3 -c "import sys; sys.exit(0 if float(sys.argv[1]) > float(sys.argv[2]) else 1)" "$(elapsed)" "$limit"; then
        echo "soak.sh: the study did not complete within $limit s" >&2
        break
    fi
done
wall=$(elapsed)
echo "  $run runs, $killed kills, $pauses pauses, $failures failures; $wall s"

kill -TERM "$console_pid" 2>/dev/null || true
for _ in $(seq 100); do
    [ -f "$out/consoles.json" ] && break
    sleep 0.1
done

status=0
"${check[@]}" check --logs "$logs" --data "$home/data" --state "$state" --participant P01 \
    --tasks "$tasks" --methods "$methods" --trials "$trials" --work "$out" --wall "$wall" \
    --lams "$LAMS_BIN" --variant "$variant, seed $seed, $run runs, $pauses pauses" \
    --want-faults "$faults" || status=1
if [ "$complete" = no ] || [ "$failures" -gt 0 ]; then
    echo "soak: FAILED (the study did not complete cleanly: $failures runs failed)"
    status=1
fi
[ "$status" -eq 0 ] && echo "soak: all checks passed ($out/report.md)"
exit "$status"
