#!/usr/bin/python3
"""probe.py ENDPOINT - a well-behaved client in a process of its own (so that no attack
in the test's process can slow it): asks for status every 5 ms until its stdin closes,
then prints its round trips (seconds) and failures as JSON."""
import json
import sys
import threading
import time

import msgpack
import zmq

stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
sock = zmq.Context().socket(zmq.DEALER)
sock.setsockopt(zmq.LINGER, 0)
sock.setsockopt(zmq.ROUTING_ID, b"prober")
sock.connect(sys.argv[1])
rtts, errors = [], []
while not stop.is_set():
    t = time.perf_counter()
    sock.send(msgpack.packb({"cmd": "status"}))
    if not sock.poll(5000):
        errors.append("timeout")
        break
    r = msgpack.unpackb(sock.recv(), raw=False)
    if not r.get("ok"):
        errors.append(r)
    rtts.append(time.perf_counter() - t)
    if len(rtts) == 1:
        print("ready", flush=True)  # the attack starts once the probe is connected
    time.sleep(0.005)
print(json.dumps({"rtts": rtts, "errors": errors}))
