#!/usr/bin/env python3
"""The two answer forms of `[llm] answer_form` against each other on the local server: for 24
random states (seeded), `lams predict --llm local` in the full form, then in the letters form,
and how often they choose the same action. The second call of a state finds the state in
the server's prompt cache, so the latencies printed here favour the letters form; compare
the forms' latency in `lams bench` runs instead (docs/llm.md, "A local model").

    python3 scripts/answer-forms.py [path/to/lams]
"""
import json, os, subprocess, statistics, random, sys, tempfile
random.seed(7)
states = []
for i in range(24):
    states.append((random.choice(['water-pouring', 'book-storage']), random.randrange(3),
                   f"{random.uniform(20,60):.1f},{random.uniform(-20,40):.1f},{random.uniform(5,45):.1f},{random.choice([180,150,120])},0,{random.choice([90,60,120])}",
                   random.choice(['0', '1'])))
lams = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), '..', 'target', 'release', 'lams')
conf = tempfile.mkdtemp()
for form in ('full', 'letters'):
    with open(os.path.join(conf, form + '.toml'), 'w') as f:
        f.write('[llm]\nanswer_form = "%s"\n' % form)
def predict(form, task, layout, pose, grip):
    p = subprocess.run([lams, 'predict', '--llm', 'local', '--config', os.path.join(conf, form + '.toml'),
                        '--task', task, '--layout', str(layout), '--pose', pose, '--gripper', grip], capture_output=True, text=True)
    return json.loads(p.stdout)
lat = {'full': [], 'letters': []}; agree_dirs = 0; agree_modes = 0; g1 = 0; tops = 0
for s in states:
    a = predict('full', *s); b = predict('letters', *s)
    lat['full'].append(a['latency_ms']); lat['letters'].append(b['latency_ms'])
    same = [a['mode'][d] == b['mode'][d] for d in ['up', 'down', 'left', 'right']]
    agree_dirs += sum(same); agree_modes += all(same); g1 += same[0]
    # largest probability difference on the up group (group 1)
    tops = max(tops, max(abs(a['probabilities']['up'][k] - b['probabilities']['up'][k]) for k in a['probabilities']['up']))
n = len(states)
q = lambda v: f"median {statistics.median(v)/1000:.2f} s, 90th pct {sorted(v)[int(0.9*(len(v)-1))]/1000:.2f} s"
print(f"{n} states: full {q(lat['full'])}; letters {q(lat['letters'])}")
print(f"same action: {agree_dirs}/{4*n} directions ({100*agree_dirs/(4*n):.0f} %), whole mode {agree_modes}/{n}, group 1 {g1}/{n}; largest group-1 probability difference {tops:.3f}")
