#!/usr/bin/env python3
"""Test driver standing in for levsim-bridge and its PIL host adapter (stdlib only).

Serial modes (protocol v1, see ../README.md) send N ζ frames per run: seq 0..N-1, the last
with the end-of-run flag, ζ as f32 (type 0x01) or f64 (type 0x02) frames (--zeta), seq N//2
sent twice (same u expected), seq N//3 first sent with a flipped byte (must be counted and
skipped, then sent intact); run 0 starts with garbage: junk bytes, a sync pair with an
unknown type, a CRC-valid frame with a NaN ζ (never answered) and a false frame start whose
CRC fails (the firmware must rescan the bytes it kept). The last run re-sends its end-of-run
ζ and expects the same answer and report again. Every answer's CRC, type and seq is checked,
and the report's steps and bad_frames against a Python model of the firmware's receiver.
  --port P                    connect to a QEMU already waiting on 127.0.0.1:P (make run-pil)
  --spawn-uart ELF            start QEMU with ELF, UART0 on -serial tcp:127.0.0.1:P, connect
UDP mode (--udp, --port P): the unchanged datagram contract (72-byte SensorDatagram in,
44-byte CommandDatagram out) against levsim_udp_peer, plus one malformed and one foreign
datagram; a ζ whose answer is late is re-sent.

--stub checks u == 1.77 + 0.1*ζ[i] (the test stub controller), f32 tolerance.
Exits non-zero on any protocol error.
"""
import argparse
import binascii
import math
import random
import socket
import struct
import subprocess
import sys
import time

# ---- serial protocol v1 ----
SYNC = b"\xA5\x5A"
T_ZETA_F32, T_ZETA_F64, T_U_F32, T_U_F64, T_REPORT = 0x01, 0x02, 0x11, 0x12, 0x21
END_OF_RUN = 0x01
ZETA_BODY = {T_ZETA_F32: struct.Struct("<IB6f"), T_ZETA_F64: struct.Struct("<IB6d")}  # 29, 53 bytes
TARGET_BODY = {T_U_F32: struct.Struct("<I4f"), T_U_F64: struct.Struct("<I4d"),      # 20, 36 bytes
               T_REPORT: struct.Struct("<IQIIII")}                                   # 28 bytes
assert [s.size for s in ZETA_BODY.values()] == [29, 53]
assert [s.size for s in TARGET_BODY.values()] == [20, 36, 28]

# ---- UDP contract of levsim_udp_peer (unchanged) ----
SENSOR = struct.Struct("<IQQ6dI")   # 72 bytes
COMMAND = struct.Struct("<IQ4d")    # 44 bytes
SENSOR_MAGIC, COMMAND_MAGIC = 0x315A564C, 0x3155564C
UDP_END_OF_RUN = 1 << 5


def fail(msg):
    sys.exit("fake_bridge: FAIL: " + msg)


def crc16(b):
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, xorout 0."""
    return binascii.crc_hqx(b, 0xFFFF)


assert crc16(b"123456789") == 0x29B1


def frame(ftype, body):
    return SYNC + bytes([ftype]) + body + struct.pack("<H", crc16(bytes([ftype]) + body))


def zeta_frame(ftype, seq, zeta, flags=0):
    return frame(ftype, ZETA_BODY[ftype].pack(seq & 0xFFFFFFFF, flags, *zeta))


def as_sent(ftype, zeta):
    """ζ as the firmware decodes it (f32 frames round to float)."""
    if ftype == T_ZETA_F32:
        return list(struct.unpack("<6f", struct.pack("<6f", *zeta)))
    return list(zeta)


class Receiver:
    """Byte-for-byte model of the firmware's receiver: yields (type, body, bad_frames so far)."""

    def __init__(self):
        self.rx = bytearray()
        self.bad = 0

    def feed(self, data):
        out = []
        for byte in data:
            self.rx.append(byte)
            rx = self.rx
            while rx:
                if rx[0] != 0xA5 or (len(rx) >= 2 and rx[1] != 0x5A):
                    del rx[0]
                    continue
                if len(rx) < 3:
                    break
                st = ZETA_BODY.get(rx[2])
                if st is None:
                    self.bad += 1
                    del rx[0]
                    continue
                need = 3 + st.size + 2
                if len(rx) < need:
                    break
                if crc16(bytes(rx[2:3 + st.size])) != struct.unpack_from("<H", rx, 3 + st.size)[0]:
                    self.bad += 1
                    del rx[0]
                    continue
                ftype, body = rx[2], bytes(rx[3:3 + st.size])
                del rx[:need]
                if all(math.isfinite(z) for z in st.unpack(body)[2:]):
                    out.append((ftype, body, self.bad))
                else:
                    self.bad += 1  # non-finite ζ: consumed, never answered
        return out


def garbage(rng):
    """Junk that costs the firmware exactly 3 bad frames, ahead of the first real frame."""
    junk = bytes(rng.choice([b for b in range(256) if b != 0xA5]) for _ in range(20))
    return (b"\x00\xff garbage " + b"\xA5\xA5\x5A\x7F"          # unknown type 0x7F
            + zeta_frame(T_ZETA_F32, 7, [0.0, math.nan, 0, 0, 0, 0])  # CRC-valid, NaN ζ
            + b"\xA5\x5A\x01" + junk)                           # false start, CRC fails on rescan


def corrupt(good, rng):
    """good with one body byte flipped such that the receiver still finds the intact copy after it."""
    for _ in range(100):
        bad = bytearray(good)
        bad[rng.randrange(3, len(good) - 2)] ^= 1 << rng.randrange(8)
        model = Receiver()
        if [f[1] for f in model.feed(bytes(bad) + good)] == [good[3:-2]] and model.bad >= 1:
            return bytes(bad)
    fail("could not build a corrupted frame")


def schedule(args, rng, run, last):
    """Chunks to send, in order: (bytes, seq, zeta as decoded, end_of_run)."""
    out = []
    for seq in range(args.n):
        ftype = {"f32": T_ZETA_F32, "f64": T_ZETA_F64}.get(args.zeta) or rng.choice([T_ZETA_F32, T_ZETA_F64])
        zeta = [rng.uniform(-5.0, 5.0) for _ in range(6)]
        end = seq == args.n - 1
        good = zeta_frame(ftype, seq, zeta, END_OF_RUN if end else 0)
        data = good
        if seq == args.n // 3:
            data = corrupt(good, rng) + good
        if run == 0 and seq == 0:
            data = garbage(rng) + data
        out.append((data, seq, as_sent(ftype, zeta), end))
        if seq == args.n // 2 or (end and last):
            out.append((good, seq, as_sent(ftype, zeta), end))
    return out


class TcpLink:
    """QEMU's -serial tcp:... server, connected to (retrying while QEMU starts)."""

    def __init__(self, host, port, timeout):
        deadline = time.monotonic() + 10.0
        while True:
            try:
                self.s = socket.create_connection((host, port), timeout=timeout)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = bytearray()

    def send(self, b):
        self.s.sendall(b)

    def recv(self, n):
        while len(self.buf) < n:
            try:
                chunk = self.s.recv(4096)
            except socket.timeout:
                fail("timed out waiting for the target")
            if not chunk:
                fail("connection closed by the target")
            self.buf += chunk
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out

    def close(self):
        self.s.close()


def read_frame(link):
    """One target -> host frame; the stream must be clean (no junk, no bad CRC)."""
    head = link.recv(3)
    if head[:2] != SYNC:
        fail(f"target sent {head.hex()} where a frame should start")
    st = TARGET_BODY.get(head[2])
    if st is None:
        fail(f"target sent unknown frame type 0x{head[2]:02X}")
    body = link.recv(st.size)
    if crc16(head[2:] + body) != struct.unpack("<H", link.recv(2))[0]:
        fail(f"CRC mismatch in a type 0x{head[2]:02X} frame from the target")
    return head[2], st.unpack(body)


def check_u(u, seq, zeta, stub):
    if stub:
        for i in range(4):
            want = 1.77 + 0.1 * zeta[i]
            if abs(u[i] - want) > 1e-5 * max(1.0, abs(want)):
                fail(f"seq {seq}: u[{i}] = {u[i]!r}, stub expects {want!r}")


def run_serial(args, link):
    rng = random.Random(args.seed)
    model = Receiver()
    u_type = None
    for run in range(args.runs):
        chunks = schedule(args, rng, run, run == args.runs - 1)
        answers, report, bad_at_report = {}, None, None
        t0 = time.perf_counter()
        for data, seq, zeta, end in chunks:
            served = model.feed(data)
            if len(served) != 1 or served[0][1][:4] != struct.pack("<I", seq):
                fail(f"test bug: the receiver model does not find seq {seq} in its chunk")
            link.send(data)
            ftype, (aseq, *u) = read_frame(link)
            if ftype not in (T_U_F32, T_U_F64):
                fail(f"expected a u frame for seq {seq}, got type 0x{ftype:02X}")
            if u_type is None:
                u_type = ftype
            elif ftype != u_type:
                fail(f"u frame type changed from 0x{u_type:02X} to 0x{ftype:02X}")
            if aseq != seq:
                fail(f"answer seq {aseq}, expected {seq}")
            check_u(u, seq, zeta, args.stub)
            if answers.setdefault(seq, u) != u:
                fail(f"re-sent seq {seq} got a different u")
            if end:
                ftype, rep = read_frame(link)
                if ftype != T_REPORT:
                    fail(f"expected the report after the end-of-run answer, got type 0x{ftype:02X}")
                if report is None:
                    report, bad_at_report = rep, served[0][2]
                    model.bad = 0  # the firmware's counters restart after a report
                elif rep != report:
                    fail(f"re-sent end-of-run ζ got a different report: {rep} != {report}")
        dt = time.perf_counter() - t0
        steps, tsum, tmin, tmax, hz, bad = report
        mean = tsum / steps if steps else 0.0
        # -icount shift=S: one instruction = 2^S ns of virtual time, so instructions = ticks * 1e9 / (hz * 2^S)
        per_insn = 2.0 ** args.icount_shift * hz / 1e9 if args.icount_shift >= 0 else 0.0
        insns = (f"{mean / per_insn:.1f} instructions/step (min {tmin / per_insn:.1f}, max {tmax / per_insn:.1f}, "
                 f"resolution {1 / per_insn:.2f})" if per_insn else "no -icount: ticks are host time")
        print(f"run {run}: {len(chunks)} round trips in {dt:.3f} s = {len(chunks) / dt:.0f}/s "
              f"(u as {'f32' if u_type == T_U_F32 else 'f64'}); report steps={steps} tick_sum={tsum} "
              f"min={tmin} max={tmax} tick_hz={hz} bad_frames={bad}; {insns}")
        if steps != args.n:
            fail(f"report says {steps} steps, expected {args.n}")
        if bad != bad_at_report:
            fail(f"report says {bad} bad frames, expected {bad_at_report}")
    link.close()


def run_udp(args):
    rng = random.Random(args.seed)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((args.host, 0))
    s.settimeout(args.resend_ms / 1000.0)
    peer = (args.host, args.port)
    frames = []
    for seq in range(args.n):
        zeta = [rng.uniform(-5.0, 5.0) for _ in range(6)]
        frames.append((seq, zeta, UDP_END_OF_RUN if seq == args.n - 1 else 0))
        if seq == args.n // 2:
            frames.append(frames[-1])

    def sensor(seq, zeta, flags=0):
        return SENSOR.pack(SENSOR_MAGIC, seq, seq * 200_000, *zeta, flags)

    s.sendto(b"LVZ1 too short", peer)  # malformed
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    resends = 0
    t0 = time.perf_counter()
    for k, (seq, zeta, flags) in enumerate(frames):
        body = sensor(seq, zeta, flags)
        if k == 1:  # the peer has locked onto us: a valid ζ from someone else is foreign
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
        magic, _, *u = COMMAND.unpack(ans)
        if magic != COMMAND_MAGIC:
            fail(f"answer magic 0x{magic:08X}")
        check_u(u, seq, zeta, args.stub)
    dt = time.perf_counter() - t0
    print(f"udp: {len(frames)} round trips in {dt:.3f} s = {len(frames) / dt:.0f}/s, {resends} re-sends; "
          f"the peer should report answered={args.n} repeated={1 + resends}(if no late answers) "
          f"restarts=0 malformed=1 foreign=1")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--udp", action="store_true", help="talk to levsim_udp_peer on --port")
    mode.add_argument("--spawn-uart", metavar="ELF", help="start QEMU with ELF, serial on --port")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=5555)
    ap.add_argument("--qemu", default="qemu-system-arm")
    ap.add_argument("--icount-shift", type=int, default=0, metavar="S",
                    help="QEMU -icount shift=S (a spawned QEMU uses it; -1: no -icount); 6 gives "
                         "sub-instruction resolution, 0 one tick per 40 instructions")
    ap.add_argument("--zeta", choices=["f32", "f64", "mix"], default="mix",
                    help="serial: ζ frame type (mix: f32 or f64 at random per frame)")
    ap.add_argument("-n", type=int, default=2000, help="ζ per run (seq 0..n-1)")
    ap.add_argument("--runs", type=int, default=1, help="serial: runs back to back (seq restarts at 0)")
    ap.add_argument("--stub", action="store_true", help="check u against the test stub's law")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=10.0, help="serial: seconds to wait for a byte")
    ap.add_argument("--resend-ms", type=float, default=50.0, help="udp: re-send a ζ after this")
    args = ap.parse_args()
    if args.n < 4:
        ap.error("-n must be at least 4")

    if args.udp:
        run_udp(args)
    elif args.spawn_uart:
        cmd = [args.qemu, "-M", "mps2-an386", "-kernel", args.spawn_uart, "-nographic", "-monitor", "none",
               "-serial", f"tcp:{args.host}:{args.port},server=on,wait=on,nodelay=on"]
        if args.icount_shift >= 0:
            cmd += ["-icount", f"shift={args.icount_shift},align=off,sleep=on"]
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        try:
            run_serial(args, TcpLink(args.host, args.port, args.timeout))
        finally:
            proc.terminate()  # the firmware never exits by itself
            proc.wait(timeout=5)
    else:
        run_serial(args, TcpLink(args.host, args.port, args.timeout))


if __name__ == "__main__":
    main()
