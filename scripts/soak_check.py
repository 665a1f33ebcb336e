#!/usr/bin/env python3
"""The soak's checks (scripts/soak.sh, docs/soak.md), on the files a soaked study left.

    soak_check.py snapshot --logs DIR --data DIR --state STATE.json
        After each kill and at the end: the checksum of every finished file (a trial log with
        its trial-end, a questionnaire with its end) is kept in STATE; a file kept before whose
        checksum changed, or that is gone, is a rewrite. Learning files must parse every time.

    soak_check.py check --logs DIR --data DIR --state STATE.json --participant P
            --tasks A,B --methods M,N --trials T --work DIR --wall SECS --lams BIN
        Every check below, a report on stdout (and in DIR/report.md); exit 1 if one failed.

Each check can fail, and says what it found:
- schedule: every (task, method, trial) of the schedule has exactly one counted log (it has its
  trial-end and is not marked repeated or interrupted); every other log of it was killed (no
  trial-end) and is marked interrupted;
- torn: every line of every log and questionnaire is JSON, but the last line a killed process
  wrote in a log it had open (the line before its interrupted mark, or a questionnaire file's
  last line that is not its end);
- questionnaires: for every task, its files answer every question and one of them ends;
- rewritten: no finished file's checksum changed between snapshots, and none went missing;
  learning files parsed at every snapshot;
- motion: every stick record (the arm told to move) says how old its input was, and it was
  younger than the watchdog's period;
- memory: the study's resident memory at the end is within 25 % (+ 16 MB) of its start, and
  so is each process's that lived a minute, over its own life;
- report: `lams report` reads every counted trial and the preferences of every task;
- faults and consoles: the mock LLM injected what the schedule said (at least one of each kind
  asked for), and the session welcomed every well-behaved console after a malformed frame.
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys

QUESTIONS = 5
DEFAULT_WATCHDOG_MS = 100


def read_lines(path):
    with open(path, "rb") as f:
        raw = f.read()
    out = []
    for line in raw.split(b"\n"):
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except ValueError:
            out.append(None)
    return out


def files(root, pred):
    found = []
    for d, _, names in os.walk(root):
        for n in names:
            p = os.path.join(d, n)
            if pred(p):
                found.append(p)
    return sorted(found)


def is_trial_log(p):
    n = os.path.basename(p)
    return n.endswith(".jsonl") and "-trial" in n


def is_questionnaire(p):
    return os.path.basename(p).startswith("questionnaire-") and p.endswith(".jsonl")


def event(v):
    return v.get("event") if isinstance(v, dict) else None


STUDY_MARKS = ("trial-repeated", "trial-skipped", "trial-mark-undone")


def is_mark(v):
    return event(v) in STUDY_MARKS


def marks(records):
    """The study's marks on a log that still count: 'interrupted', 'experimenter' (repeated),
    'skipped'; an undone mark and the one it undid are left out."""
    out = []
    for v in records:
        if event(v) == "trial-repeated":
            out.append(v.get("reason"))
        elif event(v) == "trial-skipped":
            out.append("skipped")
        elif event(v) == "trial-mark-undone" and out:
            out.pop()
    return out


def finished(path):
    recs = read_lines(path)
    if is_trial_log(path):
        return any(event(v) == "trial-end" for v in recs)
    return any(event(v) == "questionnaire-end" for v in recs)


def sha(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def compare(state):
    """Notes in STATE each finished file kept before that is gone or whose checksum changed."""
    for p, digest in state["files"].items():
        if not os.path.exists(p):
            if p not in state["missing"]:
                state["missing"].append(p)
        elif sha(p) != digest and p not in state["rewritten"]:
            state["rewritten"].append(p)


def snapshot(a):
    state = {"files": {}, "rewritten": [], "missing": [], "learning_bad": [], "snapshots": 0}
    if os.path.exists(a.state):
        with open(a.state) as f:
            state = json.load(f)
    state["snapshots"] += 1
    compare(state)
    for p in files(a.logs, lambda p: is_trial_log(p) or is_questionnaire(p)):
        if p not in state["files"] and finished(p):
            state["files"][p] = sha(p)
    for p in files(a.data, lambda p: p.endswith(".json")):
        try:
            with open(p) as f:
                v = json.load(f)
            if not isinstance(v, dict) or "task" not in v:
                raise ValueError("no task")
        except (OSError, ValueError) as e:
            state["learning_bad"].append(f"{p}: {e}")
    # A learning file lams found unreadable is moved aside: none may appear.
    for p in files(a.data, lambda p: ".corrupt" in p or p.endswith(".bad")):
        state["learning_bad"].append(f"{p}: kept aside as unreadable")
    with open(a.state, "w") as f:
        json.dump(state, f, indent=1)
    return 0


class Checks:
    def __init__(self):
        self.rows = []

    def add(self, name, ok, said):
        self.rows.append((name, ok, said))

    @property
    def ok(self):
        return all(ok for _, ok, _ in self.rows)


def watchdog_ms(header):
    settings = header.get("settings") or {}
    for k, v in settings.items():
        if k.endswith("watchdog_ms"):
            return int(v)
    return DEFAULT_WATCHDOG_MS


def check(a):
    c = Checks()
    tasks = a.tasks.split(",")
    methods = a.methods.split(",")
    logs = files(os.path.join(a.logs, a.participant), is_trial_log)
    by_trial = {}
    torn = []
    killed_logs = 0
    motion_bad = []
    sticks = 0
    for p in logs:
        recs = read_lines(p)
        head = recs[0] if recs and isinstance(recs[0], dict) else {}
        key = (head.get("task"), head.get("method"), head.get("trial"))
        by_trial.setdefault(key, []).append((p, recs))
        ended = any(event(v) == "trial-end" for v in recs)
        m = marks(recs)
        # Torn: only the last line the killed process wrote (before the study's marks).
        body = [v for v in recs if not is_mark(v)]
        bad = [i for i, v in enumerate(body) if v is None]
        if bad:
            allowed = (not ended) and "interrupted" in m and bad == [len(body) - 1]
            if not allowed:
                torn.append(f"{p}: line(s) {bad}")
        if not ended:
            killed_logs += 1
        limit = watchdog_ms(head)
        for v in body:
            if event(v) == "stick":
                sticks += 1
                age = v.get("input_age_ms")
                if age is None or age > limit:
                    motion_bad.append(f"{p}: {json.dumps(v)} (watchdog {limit} ms)")
    missing, doubled, unmarked = [], [], []
    counted = 0
    for task in tasks:
        for method in methods:
            for t in range(1, a.trials + 1):
                runs = by_trial.get((task, method, t), [])
                good = [p for p, r in runs
                        if any(event(v) == "trial-end" for v in r) and not marks(r)]
                if not good:
                    missing.append(f"{task}/{method}/trial {t}")
                elif len(good) > 1:
                    doubled.append(f"{task}/{method}/trial {t}: {good}")
                else:
                    counted += 1
                for p, r in runs:
                    if p not in good and "interrupted" not in marks(r):
                        unmarked.append(p)
    expected = len(tasks) * len(methods) * a.trials
    c.add("schedule", not (missing or doubled or unmarked),
          f"{counted} of {expected} trials have exactly one counted log"
          + (f"; missing {missing}" if missing else "")
          + (f"; counted twice {doubled}" if doubled else "")
          + (f"; other logs not marked interrupted {unmarked}" if unmarked else ""))

    # Questionnaires.
    q_bad = []
    answers_total = 0
    for task in tasks:
        qs = files(os.path.join(a.logs, a.participant, task), is_questionnaire)
        answered = set()
        ends = 0
        for p in qs:
            recs = read_lines(p)
            ended = any(event(v) == "questionnaire-end" for v in recs)
            ends += ended
            bad = [i for i, v in enumerate(recs) if v is None]
            if bad and (ended or bad != [len(recs) - 1]):
                torn.append(f"{p}: line(s) {bad}")
            for v in recs:
                if event(v) == "answer":
                    answered.add(v.get("question"))
                    answers_total += 1
        if ends != 1 or answered != set(range(1, QUESTIONS + 1)):
            q_bad.append(f"{task}: {len(qs)} files, {ends} ended, questions {sorted(answered)}")
    c.add("questionnaires", not q_bad,
          f"{len(tasks)} tasks, every question answered ({answers_total} answers written)"
          if not q_bad else f"{q_bad}")
    c.add("torn", not torn,
          f"no torn line but the last of a killed trial ({killed_logs} killed trial logs)"
          if not torn else f"{torn}")

    with open(a.state) as f:
        state = json.load(f)
    # The last snapshot's files, checked once more now.
    compare(state)
    rw = state["rewritten"] + [f"{p} (gone)" for p in state["missing"]]
    c.add("rewritten", not rw and not state["learning_bad"],
          f"{len(state['files'])} finished files unchanged over {state['snapshots']} snapshots"
          if not rw and not state["learning_bad"]
          else f"rewritten {rw}; learning {state['learning_bad']}")
    c.add("motion", not motion_bad and sticks > 0,
          f"{sticks} motion records, each on input younger than the watchdog"
          if not motion_bad and sticks else f"{sticks} records; {motion_bad[:5]}")

    # Memory: samples "seconds pid rss_kb", the study's processes in order.
    samples = []
    rss_path = os.path.join(a.work, "rss.txt")
    if os.path.exists(rss_path):
        with open(rss_path) as f:
            for line in f:
                parts = line.split()
                if len(parts) == 3:
                    samples.append((float(parts[0]), int(parts[1]), int(parts[2])))
    if samples:
        first_pid = samples[0][1]
        t_first = samples[0][0]
        # The start: the first process once it settled (after its first 10 s, if it lived them).
        settled = [s for s in samples if s[1] == first_pid and s[0] - t_first >= 10] or \
            [s for s in samples if s[1] == first_pid]
        start = settled[0][2]
        end = samples[-1][2]
        peak = max(s[2] for s in samples)
        flat = end <= start * 1.25 + 16 * 1024
        # Each process that lived a minute must be flat over its own life too (a kill restarts
        # the count, so the study's start and end alone could hide a process that grew).
        lives = {}
        for t, pid, kb in samples:
            lives.setdefault(pid, []).append((t, kb))
        longest = None
        for pid, life in lives.items():
            if life[-1][0] - life[0][0] < 60:
                continue
            own = [kb for t, kb in life if t - life[0][0] >= 10]
            grew = life[-1][1] > own[0] * 1.25 + 16 * 1024
            flat = flat and not grew
            span = life[-1][0] - life[0][0]
            if longest is None or span > longest[0]:
                longest = (span, own[0], life[-1][1])
        note = ""
        if longest:
            note = (f"; the longest-lived process ({longest[0] / 60:.0f} min): "
                    f"{longest[1] / 1024:.1f} MB to {longest[2] / 1024:.1f} MB")
        c.add("memory", flat,
              f"RSS {start / 1024:.1f} MB at the start, {end / 1024:.1f} MB at the end "
              f"(peak {peak / 1024:.1f} MB, {len(samples)} samples){note}")
    else:
        c.add("memory", False, "no RSS samples")

    # The report reads it all.
    out = os.path.join(a.work, "report")
    r = subprocess.run([a.lams, "report", a.logs, "--out", out], capture_output=True, text=True)
    said = (r.stdout + r.stderr).strip().splitlines()
    read = next((l for l in said if "trials read" in l), "")
    prefs_tasks = set()
    prefs = os.path.join(out, "preferences.csv")
    if os.path.exists(prefs):
        with open(prefs) as f:
            for line in list(f)[1:]:
                prefs_tasks.add(line.split(",")[0])
    reads_all = r.returncode == 0 and read.startswith(f"{expected} trials") and \
        prefs_tasks == set(tasks)
    c.add("report", reads_all,
          f"`lams report`: {read or 'nothing read'}; preferences of {sorted(prefs_tasks)}")

    # Faults injected, by kind.
    faults = {}
    fault_path = os.path.join(a.work, "llm-faults.jsonl")
    requests = 0
    if os.path.exists(fault_path):
        for v in read_lines(fault_path):
            if not v:
                continue
            if v.get("kind") != "server":
                requests += 1
            faults[v["fault"]] = faults.get(v["fault"], 0) + 1
    wanted = [k for k in a.want_faults.split(",") if k]
    absent = [k for k in wanted if not faults.get(k)]
    c.add("faults", not absent,
          f"{requests} LLM requests; " + ", ".join(f"{k}: {n}" for k, n in sorted(faults.items()))
          + (f"; never injected: {absent}" if absent else ""))
    console = {}
    cpath = os.path.join(a.work, "consoles.json")
    if os.path.exists(cpath):
        with open(cpath) as f:
            console = json.load(f)
    malformed = sum(console.get("malformed", {}).values())
    c.add("consoles", bool(console) and console.get("unwelcomed", 1) == 0 and malformed > 0,
          f"{console.get('attaches', 0)} attaches, {console.get('welcomes', 0)} welcomed, "
          f"{console.get('screens', 0)} screens read, {malformed} malformed frames "
          f"({console.get('malformed', {})}), {console.get('unwelcomed', '?')} unwelcomed")

    kills = []
    kpath = os.path.join(a.work, "kills.jsonl")
    if os.path.exists(kpath):
        kills = [v for v in read_lines(kpath) if v]
    llm_errors = 0
    stops = {}
    for p in logs:
        for v in read_lines(p):
            if event(v) == "llm-answer" and v.get("error"):
                llm_errors += 1
            if event(v) == "stop":
                stops[v.get("reason")] = stops.get(v.get("reason"), 0) + 1

    lines = [
        f"# Soak report ({a.variant})",
        "",
        f"- trials: {counted} of {expected} counted ({len(tasks)} tasks × {len(methods)} "
        f"methods × {a.trials} trials), {len(logs)} trial logs written",
        f"- kills (SIGKILL) survived: {len(kills)}; trial logs they interrupted: {killed_logs}",
        f"- LLM requests: {requests}; faults injected: "
        + (", ".join(f"{k} {n}" for k, n in sorted(faults.items()) if k not in ("ok", "up"))
           or "none"),
        f"- LLM answers lams logged as failed (after its retries): {llm_errors}",
        f"- the arm's stops by reason: "
        + ", ".join(f"{k} {n}" for k, n in sorted(stops.items(), key=lambda kv: str(kv[0]))),
        f"- lost records: {len(missing)} trials, torn lines: {len(torn)}",
        f"- wall time: {a.wall:.0f} s",
        "",
        "| check | ok | what it found |",
        "|---|---|---|",
    ]
    for name, ok, said in c.rows:
        lines.append(f"| {name} | {'yes' if ok else 'NO'} | {said} |")
    text = "\n".join(lines) + "\n"
    print(text)
    with open(os.path.join(a.work, "report.md"), "w") as f:
        f.write(text)
    return 0 if c.ok else 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["snapshot", "check"])
    ap.add_argument("--logs", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--state", required=True)
    ap.add_argument("--participant", default="P01")
    ap.add_argument("--tasks", default="")
    ap.add_argument("--methods", default="")
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--work", default=".")
    ap.add_argument("--wall", type=float, default=0.0)
    ap.add_argument("--lams", default="lams")
    ap.add_argument("--variant", default="short")
    ap.add_argument("--want-faults", default="")
    a = ap.parse_args()
    return snapshot(a) if a.mode == "snapshot" else check(a)


if __name__ == "__main__":
    sys.exit(main())
