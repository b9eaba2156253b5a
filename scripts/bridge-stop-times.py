#!/usr/bin/env python3
"""Measures how soon the bridge process stops an e-puck whose driver dies or freezes.

Usage: scripts/bridge-stop-times.py [TARGET_DIR] [REPEATS]

Starts `orchestrator bridge emulate` (an emulated e-puck at real speed) and `orchestrator bridge
hold` on its link (default heartbeat timeout), then REPEATS times (default 5) for each signal:
a small client connects to the bridge's socket as a robot-node would, sets the wheels turning
(`D,500,500`), sends `E` every 50 ms, and is sent SIGKILL (or SIGSTOP). Prints, per signal, the
time from the signal to the bridge's log line saying the robot acknowledged its `S`
(both clocks are this machine's wall clock). TARGET_DIR is the cargo target directory with a
debug build of the workspace (default: target).
"""
import datetime
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time

CLIENT = """
import socket, sys, time
s = socket.socket(socket.AF_UNIX)
s.connect(sys.argv[1])
s.sendall(b'D,500,500\\r')
assert s.recv(16).startswith(b'd')
print('driving', flush=True)
while True:
    time.sleep(0.05)
    s.sendall(b'E\\r')
    s.recv(64)
"""


def wait_for(path):
    deadline = time.time() + 10
    while not os.path.exists(path):
        if time.time() > deadline:
            sys.exit(f"{path} never appeared")
        time.sleep(0.01)


def main():
    target = sys.argv[1] if len(sys.argv) > 1 else "target"
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    orchestrator = os.path.join(target, "debug", "orchestrator")
    work = tempfile.mkdtemp(prefix="bridge-stop-times-")
    link, sock, log = (os.path.join(work, name) for name in ("epuck", "bridge.sock", "bridge.log"))
    emulator = subprocess.Popen([orchestrator, "bridge", "emulate", "--link", link], stdout=subprocess.DEVNULL)
    wait_for(link)
    bridge = subprocess.Popen([orchestrator, "bridge", "hold", "--port", link, "--listen", sock],
                              stdout=subprocess.DEVNULL, stderr=open(log, "w"))
    wait_for(sock)

    def acknowledged():
        with open(log) as text:
            return [line for line in text if "stopped the robot" in line]

    results = {"SIGKILL": [], "SIGSTOP": []}
    try:
        for name in [name for name in results for _ in range(repeats)]:
            before = len(acknowledged())
            client = subprocess.Popen([sys.executable, "-c", CLIENT, sock], stdout=subprocess.PIPE)
            assert client.stdout.readline().strip() == b"driving"
            time.sleep(0.3)
            sent = time.time()
            os.kill(client.pid, getattr(signal, name))
            deadline = time.time() + 5
            while len(acknowledged()) == before and time.time() < deadline:
                time.sleep(0.005)
            lines = acknowledged()
            if len(lines) == before:
                sys.exit(f"{name}: the bridge never stopped the robot; see {log}")
            stamp = datetime.datetime.strptime(lines[-1].split()[0][:26], "%Y-%m-%dT%H:%M:%S.%f")
            results[name].append((stamp.replace(tzinfo=datetime.timezone.utc).timestamp() - sent) * 1000)
            client.kill()
            client.wait()
    finally:
        bridge.send_signal(signal.SIGTERM)
        bridge.wait()
        emulator.send_signal(signal.SIGTERM)
        emulator.wait()
        shutil.rmtree(work, ignore_errors=True)
    for name, ms in results.items():
        print(f"{name} to the robot's acknowledged S, ms: {' '.join(f'{m:.1f}' for m in ms)} (median {statistics.median(ms):.1f})")


if __name__ == "__main__":
    main()
