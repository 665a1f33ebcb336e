#!/usr/bin/env python3
"""What happens on the local server when a prediction comes while its slot is still warming
([llm] warm_cache)? Real time, not the bench's virtual clock.

    python3 scripts/warm-overlap.py [--rounds 3] [--after-ms 100]

Each round makes a new prompt prefix (instructions and 40 rules no cache has seen), sends it
as lams warms it (one token, slot 0, an empty user part), and `--after-ms` later a
prediction-shaped request with that prefix and a short state, to slot 0 as well. Prints, per
request, its time, the prompt tokens the server processed and those it took from its cache:
the prediction should wait in the slot for the warming, then process only its state.
"""
import argparse, json, os, random, threading, time, urllib.request

ap = argparse.ArgumentParser()
ap.add_argument("--rounds", type=int, default=3)
ap.add_argument("--after-ms", type=int, default=100)
ap.add_argument("--url", default="http://127.0.0.1:%s/v1" % os.environ.get("LAMS_LOCAL_LLM_PORT", "8080"))
a = ap.parse_args()


def post(body, out, key):
    start = time.time()
    req = urllib.request.Request(a.url + "/chat/completions", json.dumps(body).encode(),
                                 {"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=120) as r:
        timings = json.loads(r.read()).get("timings", {})
    out[key] = (time.time() - start, timings.get("prompt_n"), timings.get("cache_n"))


for n in range(a.rounds):
    system = "You help a person who drives a robot arm.\n" + "\n".join(
        f"{i + 1}. Use Move up for the up direction when the gripper is {random.random():.4f} cm above the cup."
        for i in range(40))
    warm = {"model": "local", "max_tokens": 1, "id_slot": 0,
            "messages": [{"role": "system", "content": system}, {"role": "user", "content": ""}]}
    predict = {"model": "local", "max_tokens": 34, "id_slot": 0, "logprobs": True, "top_logprobs": 20,
               "messages": [{"role": "system", "content": system},
                            {"role": "user", "content": "Task: pour.\nRobot arm: position (x, y, z) = (40, 35, 20) cm.\n"}]}
    out = {}
    w = threading.Thread(target=post, args=(warm, out, "warming"))
    p = threading.Thread(target=post, args=(predict, out, "prediction"))
    w.start()
    time.sleep(a.after_ms / 1000)
    p.start()
    w.join()
    p.join()
    for key in ("warming", "prediction"):
        took, processed, cached = out[key]
        print(f"round {n + 1} {key:10} {took:5.2f} s  processed {processed} prompt tokens, {cached} from the cache")
