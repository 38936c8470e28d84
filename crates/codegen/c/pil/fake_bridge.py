#!/usr/bin/env python3
"""Test driver standing in for levsim-bridge (stdlib only).

Serial mode (default): connects to QEMU's serial TCP port, sends N CRC-framed ζ
(seq 0..N-1, the last with the end-of-run flag, one seq re-sent mid-run, garbage
and a false "LVZ1" start before the first frame), checks every answer's CRC and
seq, then reads and prints the firmware's LVR1 report.

UDP mode (--udp): same run as bare datagrams to levsim_udp_peer (no CRC), plus
one malformed and one foreign datagram; re-sends a ζ whose answer is late.

  fake_bridge.py [--host 127.0.0.1] [--port 5555] [-n 2000] [--runs 1] [--stub]
  fake_bridge.py --udp --port 5600 [-n 2000] [--stub]

--stub checks u == 1.77 + 0.1*ζ[i] (the test stub controller), f32 tolerance.
Exits non-zero on any protocol error.
"""
import argparse
import random
import socket
import struct
import sys
import time
import zlib

SENSOR = struct.Struct("<IQQ6dI")   # 72 bytes
COMMAND = struct.Struct("<IQ4d")    # 44 bytes
REPORT = struct.Struct("<IQQIIII")  # 36 bytes
SENSOR_MAGIC, COMMAND_MAGIC, REPORT_MAGIC = 0x315A564C, 0x3155564C, 0x3152564C
END_OF_RUN = 1 << 5
assert SENSOR.size == 72 and COMMAND.size == 44 and REPORT.size == 36


def crc(b):
    return struct.pack("<I", zlib.crc32(b) & 0xFFFFFFFF)


def sensor(seq, zeta, flags=0):
    return SENSOR.pack(SENSOR_MAGIC, seq, seq * 200_000, *zeta, flags)


def fail(msg):
    sys.exit("fake_bridge: FAIL: " + msg)


def check_answer(body, seq, zeta, stub):
    magic, aseq, *u = COMMAND.unpack(body)
    if magic != COMMAND_MAGIC:
        fail(f"answer magic 0x{magic:08X}")
    if aseq != seq:
        fail(f"answer seq {aseq}, expected {seq}")
    if stub:
        for i in range(4):
            want = 1.77 + 0.1 * zeta[i]
            if abs(u[i] - want) > 1e-5 * max(1.0, abs(want)):
                fail(f"seq {seq}: u[{i}] = {u[i]!r}, stub expects {want!r}")
    return u


def schedule(n, rng):
    """(seq, ζ, flags) in send order: 0..n-1, seq n//2 sent twice, the last flagged end of run."""
    out = []
    for seq in range(n):
        zeta = [rng.uniform(-5.0, 5.0) for _ in range(6)]
        flags = END_OF_RUN if seq == n - 1 else 0
        out.append((seq, zeta, flags))
        if seq == n // 2:
            out.append((seq, zeta, flags))  # a re-send: same seq, same answer
    return out


def recv_exact(s, n):
    buf = bytearray()
    while len(buf) < n:
        chunk = s.recv(n - len(buf))
        if not chunk:
            fail("connection closed by the target")
        buf += chunk
    return bytes(buf)


def run_serial(args, rng):
    s = socket.create_connection((args.host, args.port), timeout=args.timeout)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for run in range(args.runs):
        frames = schedule(args.n, rng)
        if run == 0:  # garbage, then a false frame start the CRC must reject
            s.sendall(b"\x00\xffgarbage LV" + b"LVZ1" + bytes(range(40)))
        answers = {}
        t0 = time.perf_counter()
        for seq, zeta, flags in frames:
            body = sensor(seq, zeta, flags)
            s.sendall(body + crc(body))
            ans = recv_exact(s, COMMAND.size + 4)
            if crc(ans[:-4]) != ans[-4:]:
                fail(f"answer CRC mismatch at seq {seq}")
            u = check_answer(ans[:-4], seq, zeta, args.stub)
            if seq in answers and answers[seq] != u:
                fail(f"re-sent seq {seq} got a different u")
            answers[seq] = u
        dt = time.perf_counter() - t0
        rep = recv_exact(s, REPORT.size + 4)
        if crc(rep[:-4]) != rep[-4:]:
            fail("report CRC mismatch")
        magic, steps, tsum, tmin, tmax, hz, crc_errors = REPORT.unpack(rep[:-4])
        if magic != REPORT_MAGIC:
            fail(f"report magic 0x{magic:08X}")
        mean = tsum / steps if steps else 0.0
        print(f"run {run}: {len(frames)} round trips in {dt:.3f} s = {len(frames) / dt:.0f} /s; "
              f"report: steps={steps} ticks mean={mean:.2f} min={tmin} max={tmax} "
              f"tick_hz={hz} crc_errors={crc_errors}; "
              f"=> {mean / hz * 1e9:.0f} ns/step of virtual time "
              f"(= instructions/step under -icount shift=0)")
        if steps != args.n:
            fail(f"report says {steps} steps, expected {args.n}")
    s.close()


def run_udp(args, rng):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((args.host, 0))
    s.settimeout(args.resend_ms / 1000.0)
    peer = (args.host, args.port)
    frames = schedule(args.n, rng)
    s.sendto(b"LVZ1 too short", peer)                  # malformed
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    resends = 0
    t0 = time.perf_counter()
    for k, (seq, zeta, flags) in enumerate(frames):
        body = sensor(seq, zeta, flags)
        if k == 1:  # after the peer locked onto us: a valid ζ from someone else
            stranger.sendto(sensor(999, zeta), peer)
        while True:
            s.sendto(body, peer)
            try:
                while True:
                    ans, _ = s.recvfrom(2048)
                    if len(ans) != COMMAND.size:
                        fail(f"answer of {len(ans)} bytes")
                    if COMMAND.unpack(ans)[1] == seq:
                        break  # stale answers to earlier re-sends are skipped
                break
            except socket.timeout:
                resends += 1
        check_answer(ans, seq, zeta, args.stub)
    dt = time.perf_counter() - t0
    print(f"udp: {len(frames)} round trips in {dt:.3f} s = {len(frames) / dt:.0f} /s, "
          f"{resends} re-sends; expect the peer to report answered={args.n} repeated>=1 "
          f"malformed=1 foreign=1")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=5555)
    ap.add_argument("-n", type=int, default=2000, help="ζ per run (seq 0..n-1)")
    ap.add_argument("--runs", type=int, default=1, help="serial: runs back to back (seq restarts at 0)")
    ap.add_argument("--udp", action="store_true", help="talk to levsim_udp_peer instead of QEMU")
    ap.add_argument("--stub", action="store_true", help="check u against the test stub's law")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=10.0, help="serial: seconds to wait for a byte")
    ap.add_argument("--resend-ms", type=float, default=50.0, help="udp: re-send a ζ after this")
    args = ap.parse_args()
    if args.n < 2:
        ap.error("-n must be at least 2")
    rng = random.Random(args.seed)
    (run_udp if args.udp else run_serial)(args, rng)


if __name__ == "__main__":
    main()
