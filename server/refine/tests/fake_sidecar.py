"""A scripted stand-in for sim/sidecar.py, for the client's tests:
`python3 fake_sidecar.py MODE [RESETS]` (RESETS: a file each reset's seed is appended to).

good     a point hand that moves 1 cm per unit of action; success within 2 cm of the goal
garbage  answers hello, then writes a line that is not JSON
noanswer answers hello, then a JSON line without "ok"
hang     answers hello and reset, then never answers step
stall    answers hello, then never answers reset (and exits when its stdin closes)
crash    answers hello, then dies on reset with a message on stderr
long     answers hello, then writes a line of 2 MB
version  answers hello with protocol 99
"""
import json
import sys
import time

mode = sys.argv[1]
tcp = [0.0, 0.6, 0.2]
goal = [0.1, 0.6, 0.1]
steps = 0


def say(obj):
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def observation():
    return {"vector": tcp + [1.0] + [0.0] * 32 + goal, "tcp": tcp, "goal": goal}


for line in sys.stdin:
    req = json.loads(line)
    op = req["op"]
    if op == "hello":
        say({"ok": True, "protocol": 99 if mode == "version" else 1, "engine": {}, "tasks": ["point-v0"]})
    elif op == "close":
        say({"ok": True})
        break
    elif mode == "garbage":
        sys.stdout.write("Warning: something printed to stdout\n")
        sys.stdout.flush()
    elif mode == "noanswer":
        say({"observation": None})
    elif mode == "stall":
        sys.stdin.read()  # until the client kills us or goes away
        break
    elif mode == "crash":
        sys.stderr.write("Traceback (most recent call last):\nRuntimeError: boom in the simulator\n")
        sys.stderr.flush()
        sys.exit(3)
    elif mode == "long":
        sys.stdout.write("x" * (2 << 20) + "\n")
        sys.stdout.flush()
    elif op == "reset":
        if req["task"] != "point-v0":
            say({"ok": False, "error": f"unknown task {req['task']!r}"})
            continue
        tcp = [0.0, 0.6, 0.2]
        steps = 0
        if len(sys.argv) > 2:
            with open(sys.argv[2], "a") as log:
                log.write(f"{req['seed']}\n")
        say({"ok": True, "observation": observation(), "views": [],
             "workspace": {"min": [-0.5, 0.4, 0.05], "max": [0.5, 1.0, 0.3]}, "max_steps": 200})
    elif op == "step":
        if mode == "hang":
            time.sleep(3600)
        a = req["action"]
        tcp = [tcp[k] + 0.01 * max(-1.0, min(1.0, a[k])) for k in range(3)]
        steps += 1
        d = sum((tcp[k] - goal[k]) ** 2 for k in range(3)) ** 0.5
        say({"ok": True, "observation": observation(), "reward": -d, "success": d < 0.02,
             "truncated": steps >= 200})
