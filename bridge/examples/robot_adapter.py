#!/usr/bin/env python3
"""An example robot adapter for the robot bridge protocol (docs/bridge-protocol.md), in plain
Python 3 (standard library only), the starting point of a ROS 2 adapter: replace `Robot` with
your robot's driver (publish the goal on /goal_pose, read /odom for the pose, ...).

    python3 bridge/examples/robot_adapter.py --listen 127.0.0.1:7400 [--speed 0.2] [--speedup 1] [--key-file FILE]

Its "robot" is a point that drives straight to each goal. It prints `listening on ADDR`, then
one JSON line per arrival, serves one node at a time, and stops the robot when the node is silent
for 1 s or the connection closes. With --key-file (the fleet secret) every node must
authenticate first (docs/bridge-protocol.md, "Authentication"); one that cannot is refused.
"""
import argparse
import hashlib
import hmac
import json
import math
import os
import socket
import sys
import time

PROTOCOL, VERSION = "mrc-bridge", 1
MAX_FRAME = 64 * 1024
WATCHDOG_S = 1.0


class Robot:
    def __init__(self, speed):
        self.x, self.y, self.heading = 0.0, 0.0, math.pi / 2
        self.goal = None  # (id, x, y)
        self.speed = speed

    def advance(self, dt):
        """Moves for dt seconds; returns the goal id on arrival."""
        if self.goal is None:
            return None
        goal_id, gx, gy = self.goal
        dx, dy = gx - self.x, gy - self.y
        distance = math.hypot(dx, dy)
        step = self.speed * dt
        if distance <= step:
            self.x, self.y, self.goal = gx, gy, None
            return goal_id
        self.heading = math.atan2(dy, dx)
        self.x += dx / distance * step
        self.y += dy / distance * step
        return None

    def pose(self):
        return {"x_m": self.x, "y_m": self.y, "heading_rad": self.heading}


def mac(key, *parts):
    return hmac.new(key, b"".join(parts), hashlib.sha256).digest()


class Session:
    """An authenticated connection: every line is HEX(tag) SPACE JSON."""

    def __init__(self, key):
        self.key, self.sent, self.received = key, 0, 0

    def seal(self, json_bytes):
        tag = mac(self.key, b"robot", self.sent.to_bytes(8, "little"), json_bytes)[:16]
        self.sent += 1
        return tag.hex().encode() + b" " + json_bytes

    def open(self, line):
        tag_hex, _, json_bytes = line.partition(b" ")
        expected = mac(self.key, b"node", self.received.to_bytes(8, "little"), json_bytes)[:16]
        self.received += 1
        if not hmac.compare_digest(tag_hex, expected.hex().encode()):
            raise ConnectionError("a line failed its authentication tag")
        return json_bytes


def send(conn, message, session=None):
    line = json.dumps(message, separators=(",", ":")).encode()
    if session is not None:
        line = session.seal(line)
    conn.sendall(line + b"\n")


def read_line(conn, pending):
    while b"\n" not in pending:
        data = conn.recv(4096)
        if not data:
            raise ConnectionError("the node closed the connection")
        pending += data
        if len(pending) > MAX_FRAME:
            raise ConnectionError("a frame longer than 64 KiB")
    return pending.split(b"\n", 1)


def authenticate(conn, key):
    """Challenge, check the node's proof, accept: the session's key, and what the node sent since."""
    robot_nonce = os.urandom(16)
    send(conn, {"challenge": {"nonce": robot_nonce.hex()}})
    conn.settimeout(WATCHDOG_S)
    line, pending = read_line(conn, b"")
    proof = json.loads(line).get("proof")
    if proof is None:
        raise ConnectionError("refused a node: it sent no proof (it has no fleet secret)")
    node_nonce = bytes.fromhex(proof["nonce"])
    expected = mac(key, b"mrc-bridge node", robot_nonce, node_nonce)
    if len(node_nonce) != 16 or not hmac.compare_digest(bytes.fromhex(proof["mac"]), expected):
        raise ConnectionError("refused a node: it does not know the fleet secret")
    send(conn, {"accepted": {"mac": mac(key, b"mrc-bridge robot", node_nonce, robot_nonce).hex()}})
    return Session(mac(key, b"mrc-bridge session", robot_nonce, node_nonce)), pending


def serve(conn, robot, key):
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    session, pending = authenticate(conn, key) if key is not None else (None, b"")
    conn.settimeout(0.005)
    send(conn, {"hello": {"protocol": PROTOCOL, "version": VERSION, "robot": "example point robot (Python)"}}, session)
    heard = last = last_pose = time.monotonic()
    while True:
        try:
            data = conn.recv(4096)
            if not data:
                raise ConnectionError("the node closed the connection")
            pending += data
            heard = time.monotonic()
        except socket.timeout:
            pass
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            message = json.loads(session.open(line) if session is not None else line)
            (kind, body), = message.items()
            if kind == "hello":
                if (body["protocol"], body["version"]) != (PROTOCOL, VERSION):
                    raise ConnectionError(f"the node speaks {body['protocol']} {body['version']}")
            elif kind == "origin":
                pose = body["pose"]
                robot.x, robot.y, robot.heading = pose["x_m"], pose["y_m"], pose["heading_rad"]
            elif kind == "goal":
                robot.goal = (body["id"], body["x_m"], body["y_m"])
            elif kind == "stop":
                robot.goal = None
        if len(pending) > MAX_FRAME:
            raise ConnectionError("a frame longer than 64 KiB")
        if time.monotonic() - heard > WATCHDOG_S:
            raise ConnectionError("the node went silent")
        now = time.monotonic()
        arrived = robot.advance(now - last)
        last = now
        if arrived is not None:
            send(conn, {"arrived": {"id": arrived}}, session)
            print(json.dumps({"arrived": arrived, "x_m": robot.x, "y_m": robot.y}), flush=True)
        elif robot.goal is not None and now - last_pose > 0.05:
            send(conn, {"pose": {"pose": robot.pose()}}, session)
            last_pose = now


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", default="127.0.0.1:7400")
    parser.add_argument("--speed", type=float, default=0.2)
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("--key-file", help="the fleet secret: authenticate every node")
    args = parser.parse_args()
    # The secret is the file's bytes without surrounding whitespace, as the fleet reads it.
    key = open(args.key_file, "rb").read().strip() if args.key_file else None
    host, port = args.listen.rsplit(":", 1)
    server = socket.create_server((host, int(port)))
    print("listening on %s:%d" % server.getsockname()[:2], flush=True)
    robot = Robot(args.speed * args.speedup)
    while True:
        conn, _ = server.accept()
        try:
            serve(conn, robot, key)
        except (ConnectionError, OSError, ValueError, KeyError) as error:
            print(f"node connection ended: {error}", file=sys.stderr)
        finally:
            robot.goal = None  # whatever ended the connection, the robot stops
            conn.close()


if __name__ == "__main__":
    main()
