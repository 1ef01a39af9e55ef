"""Reads lancio-rt's candump -l log (--log-can) into per-tick events (tests/rt_hil)."""
import struct

TICK, TICK_DONE, BALL, PALM = 0x601, 0x6F2, 0x6F3, 0x3E1
POSITION_MOVE, VELOCITY_MOVE, SET_CONTROL_MODE = 27, 28, 9
TICKS_PER_DEG = 65536.0 / 360.0
VEL_SCALE = 256.0 / 1000.0  # VELOCITY_MOVE raw = 2^8 * ticks/s / 1000


def read(path):
    """Frames as (timestamp s, id, data bytes); error frames (8-digit ids) are kept with their full id."""
    out = []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if len(parts) != 3 or '#' not in parts[2]:
                continue
            ident, _, hexdata = parts[2].partition('#')
            out.append((float(parts[0].strip('()')), int(ident, 16), bytes.fromhex(hexdata)))
    return out


def joint_of(board, axis):
    return (board - 1) * 2 + axis


class Log:
    """The log cut at the TICK frames lancio-rt sends. A frame lancio-rt sends before TICK(t) went out in
    controller tick t (tx_tick); a frame the sim answers after TICK(t) is the state at the end of tick t
    (rx_tick). Both are 'the last TICK number seen' (+1 for commands)."""

    def __init__(self, path):
        self.frames = read(path)
        self.ticks = []          # tick numbers of the TICK frames, in order
        self.commands = []       # (tx_tick, joint, cmd, payload) host -> board polling commands
        self.ball = []           # (rx_tick, x, y, z, state)
        self.palm = {}           # rx_tick -> (x, y, z)
        self.positions = {}      # rx_tick -> {board: (pos0_deg, pos1_deg)}
        self.tick_index = {}     # tick number -> position of its TICK frame in self.ticks
        self.tick_time = {}      # tick number -> wall-clock time its TICK frame went out (s)
        last = -1
        for ts, ident, d in self.frames:
            if ident == TICK and len(d) == 8:
                last = struct.unpack_from('<I', d, 0)[0]
                self.tick_index[last] = len(self.ticks)
                self.tick_time[last] = ts
                self.ticks.append(last)
            elif ident <= 0x7FF and (ident >> 8) == 0 and ((ident >> 4) & 0xF) == 0 and len(d) >= 1:
                board, axis, cmd = ident & 0xF, d[0] >> 7, d[0] & 0x7F
                self.commands.append((last + 1, joint_of(board, axis), cmd, d[1:]))
            elif ident == BALL and len(d) >= 7:
                x, y, z = struct.unpack_from('<hhh', d, 0)
                self.ball.append((last, x * 1e-4, y * 1e-4, z * 1e-4, d[6]))
            elif ident == PALM and len(d) >= 6:
                x, y, z = struct.unpack_from('<hhh', d, 0)
                self.palm[last] = (x * 1e-4, y * 1e-4, z * 1e-4)
            elif ident <= 0x7FF and (ident >> 8) == 1 and (ident & 0xF) == 1 and len(d) == 8:
                board = (ident >> 4) & 0xF
                p0, p1 = struct.unpack_from('<ii', d, 0)
                self.positions.setdefault(last, {})[board] = (p0 / TICKS_PER_DEG, p1 / TICKS_PER_DEG)

    def ticks_between(self, a, b):
        """TICK frames sent from the end of controller tick a up to (not including) the one ending tick b."""
        return self.tick_index[b] - self.tick_index[a]

    def position_deg(self, joint, tick):
        b = self.positions.get(tick, {}).get(1 + joint // 2)
        return None if b is None else b[joint % 2]


def vel_deg_s(payload):
    raw = struct.unpack_from('<h', payload, 0)[0]
    return raw / VEL_SCALE / TICKS_PER_DEG
