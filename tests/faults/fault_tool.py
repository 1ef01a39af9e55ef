#!/usr/bin/env python3
"""What the fault cases (tests/faults) inject and observe on their own: standard library only.

  fault_tool.py flood --unix PATH [--tcp HOST:PORT] --count N [--seconds S]
      Opens N idle connections to each socket and holds them (re-opening those the server closed, every 0.5 s)
      until killed or S seconds passed; prints "flood: N unix + N tcp open" once they are all open, and at the end
      how many the server closed.
  fault_tool.py send IF ID#HEX
      Sends one CAN frame on IF (e.g. a command from another bus master).
  fault_tool.py ticks IF FIRST COUNT JOINT
      Drives a lockstep lancio-sim alone (its master is gone): sends TICK FIRST .. FIRST+COUNT-1, waits for
      each TICK_DONE, and prints one JSON line per tick: {"tick": k, "velocity_deg_s": v, "position_deg": q}
      of JOINT from the boards' VELOCITY and POSITION frames.
"""
import json
import signal
import socket
import struct
import sys
import time

CAN_FRAME = struct.Struct('=IB3x8s')
TICK, TICK_DONE = 0x601, 0x6F2
TICKS_PER_DEG = 65536.0 / 360.0


def can_socket(ifname):
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((ifname,))
    return s


def send_frame(s, ident, data):
    s.send(CAN_FRAME.pack(ident, len(data), data.ljust(8, b'\0')))


def cmd_send(ifname, spec):
    ident, _, hexdata = spec.partition('#')
    s = can_socket(ifname)
    send_frame(s, int(ident, 16), bytes.fromhex(hexdata))


def cmd_ticks(ifname, first, count, joint):
    s = can_socket(ifname)
    s.settimeout(2.0)
    board, axis = 1 + joint // 2, joint % 2
    for k in range(first, first + count):
        send_frame(s, TICK, struct.pack('<II', k, 10000))
        vel = pos = None
        while True:
            ident, n, data = CAN_FRAME.unpack(s.recv(16))
            if ident == TICK_DONE and struct.unpack_from('<I', data)[0] == k:
                break
            if ident == 0x100 | board << 4 | 7 and n >= 4:  # VELOCITY [v0, v1, a0, a1] i16, raw * 1000 / 32 ticks/s
                vel = struct.unpack_from('<h', data, 2 * axis)[0] * 1000.0 / 32.0 / TICKS_PER_DEG
            if ident == 0x100 | board << 4 | 1 and n == 8:  # POSITION [pos0, pos1] i32 ticks
                pos = struct.unpack_from('<i', data, 4 * axis)[0] / TICKS_PER_DEG
        print(json.dumps({'tick': k, 'velocity_deg_s': vel, 'position_deg': pos}), flush=True)


def cmd_flood(unix_path, tcp, count, seconds):
    def connect(kind):
        if kind == 'unix':
            c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            c.connect(unix_path)
        else:
            host, _, port = tcp.rpartition(':')
            c = socket.create_connection((host, int(port)))
        c.setblocking(False)
        return c

    kinds = ['unix'] + (['tcp'] if tcp else [])
    conns = {k: [connect(k) for _ in range(count)] for k in kinds}
    print(f"flood: {count} unix + {count if tcp else 0} tcp open", flush=True)
    end = time.monotonic() + seconds if seconds > 0 else None
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    hold.closed = 0
    try:
        hold(conns, kinds, connect, end)
    finally:
        print(f"flood: the server closed {hold.closed} connections", flush=True)


def hold(conns, kinds, connect, end):
    while end is None or time.monotonic() < end:
        time.sleep(0.5)
        for k in kinds:
            for i, c in enumerate(conns[k]):
                try:
                    if c.recv(1) == b'':
                        raise ConnectionError
                except BlockingIOError:
                    continue
                except OSError:
                    pass
                hold.closed += 1  # the server closed it: open another one, the flood goes on
                c.close()
                try:
                    conns[k][i] = connect(k)
                except OSError:
                    pass


def main(argv):
    if len(argv) >= 2 and argv[1] == 'send' and len(argv) == 4:
        return cmd_send(argv[2], argv[3])
    if len(argv) >= 2 and argv[1] == 'ticks' and len(argv) == 6:
        return cmd_ticks(argv[2], int(argv[3]), int(argv[4]), int(argv[5]))
    if len(argv) >= 2 and argv[1] == 'flood':
        opts = dict(zip(argv[2::2], argv[3::2]))
        return cmd_flood(opts['--unix'], opts.get('--tcp'), int(opts.get('--count', '40')),
                         float(opts.get('--seconds', '0')))
    sys.stderr.write(__doc__)
    return 2


if __name__ == '__main__':
    sys.exit(main(sys.argv) or 0)
