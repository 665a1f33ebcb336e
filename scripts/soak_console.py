#!/usr/bin/env python3
"""Experimenter consoles misbehaving on lams' consoles socket, for the soak (docs/soak.md).

Round after round until SIGTERM: a console attaches as `lams attach` does (the session's
welcome, then hello), reads the screens for a while, sends a notice and detaches; between
those, one connection sends a malformed frame — a length over the limit, a body that is not
JSON, an oversized frame, a frame cut short, a command before its hello — and each time a
well-behaved console then checks the session still welcomes it. The wire: a 4-byte big-endian
length, then that many bytes of JSON (src/runtime/attach/wire.rs).

    soak_console.py SOCKET SUMMARY.json [--seed N]

On SIGTERM it writes what it did to SUMMARY.json: attaches, welcomes, screens read, malformed
frames sent by kind, and the times the session did not welcome a console that came after a
malformed one while the socket was there (`unwelcomed`: the soak's check wants none).
"""

import json
import random
import signal
import socket
import struct
import sys
import time

MAX_TO_SESSION = 256 * 1024
PROTOCOL = 1

stats = {
    "attaches": 0,
    "welcomes": 0,
    "screens": 0,
    "malformed": {},
    "unwelcomed": 0,
    "refused": 0,
}
stopping = False


def on_term(*_):
    global stopping
    stopping = True


def frame(obj):
    body = json.dumps(obj).encode()
    return struct.pack(">I", len(body)) + body


def read_frame(s, limit=16 * 1024 * 1024):
    head = b""
    while len(head) < 4:
        chunk = s.recv(4 - len(head))
        if not chunk:
            return None
        head += chunk
    (n,) = struct.unpack(">I", head)
    if n > limit:
        return None
    body = b""
    while len(body) < n:
        chunk = s.recv(min(65536, n - len(body)))
        if not chunk:
            return None
        body += chunk
    try:
        return json.loads(body)
    except ValueError:
        return None


def connect(path):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5.0)
    s.connect(path)
    return s


def attach(path, seconds, rng):
    """A console that behaves: welcome, hello, screens for `seconds`, a notice, detach.
    True when welcomed; None when nobody listens (the study is between runs)."""
    try:
        s = connect(path)
    except OSError:
        stats["refused"] += 1
        return None
    stats["attaches"] += 1
    try:
        welcome = read_frame(s)
        if not welcome or welcome.get("type") != "welcome":
            return False
        stats["welcomes"] += 1
        s.sendall(frame({"type": "hello", "body": {"protocol": PROTOCOL}}))
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds and not stopping:
            msg = read_frame(s)
            if msg is None:
                break
            if msg.get("type") == "screen":
                stats["screens"] += 1
        if rng.random() < 0.5:
            note = {"command": "notice", "body": "soak console checking in"}
            s.sendall(frame({"type": "command", "body": note}))
        return True
    except OSError:
        return True if stats["welcomes"] else False
    finally:
        s.close()


def malformed(path, kind):
    """One connection that sends a malformed frame of `kind`."""
    try:
        s = connect(path)
    except OSError:
        stats["refused"] += 1
        return False
    try:
        read_frame(s)
        if kind == "bad-length":
            s.sendall(struct.pack(">I", 0xFFFFFFFF) + b"{}")
        elif kind == "bad-json":
            body = b'{"type": "hello", "body": {"protocol": 1'
            s.sendall(struct.pack(">I", len(body)) + body)
        elif kind == "oversized":
            body = b'{"type":"command","body":{"command":"notice","body":"' + b"x" * (
                MAX_TO_SESSION + 1024
            ) + b'"}}'
            s.sendall(struct.pack(">I", len(body)) + body)
        elif kind == "cut-short":
            s.sendall(struct.pack(">I", 400) + b'{"type": "hel')
        elif kind == "command-before-hello":
            s.sendall(frame({"type": "command", "body": {"command": "end-trial"}}))
        # The session closes it (with a bye, or not): read until it does.
        s.settimeout(3.0)
        while read_frame(s) is not None:
            pass
    except OSError:
        pass
    finally:
        s.close()
    stats["malformed"][kind] = stats["malformed"].get(kind, 0) + 1
    return True


def main():
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    path, summary = sys.argv[1], sys.argv[2]
    seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 1
    rng = random.Random(seed)
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    kinds = ["bad-length", "bad-json", "oversized", "cut-short", "command-before-hello"]
    i = 0
    while not stopping:
        attach(path, rng.uniform(1.0, 6.0), rng)
        if stopping:
            break
        time.sleep(rng.uniform(0.5, 3.0))
        if malformed(path, kinds[i % len(kinds)]):
            i += 1
            # The session must still welcome the next console. A session killed meanwhile
            # refuses (its socket file is left behind): only a console that connected and was
            # never welcomed, three times over, counts against it.
            tries = []
            for _ in range(3):
                tries.append(attach(path, 0.5, rng))
                if tries[-1] is not False:
                    break
                time.sleep(1.0)
            if all(t is False for t in tries):
                stats["unwelcomed"] += 1
        time.sleep(rng.uniform(0.5, 3.0))
    with open(summary, "w") as f:
        json.dump(stats, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
