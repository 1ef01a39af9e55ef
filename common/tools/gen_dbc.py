#!/usr/bin/env python3
"""Writes common/lancio.dbc, the DBC of every lancio CAN frame (docs/design.md "CAN protocol").

The DBC is committed; rerun this after a protocol change (python3 common/tools/gen_dbc.py) and let
tests/common (dbc_test) prove it still agrees with common/src/protocol.cpp.
DBC has no wildcards, so the per-board messages are written once per board 1..8.
"""
import os
import sys

TICK_DEG = 360.0 / 65536.0                 # one iCubDegree in degrees
VM_VEL = 1000.0 / 256.0 * TICK_DEG        # VELOCITY_MOVE raw -> deg/s (shift 8)
VM_ACC = 1e6 / 256.0 * TICK_DEG           # VELOCITY_MOVE raw -> deg/s^2
FB_VEL = 1000.0 / 32.0 * TICK_DEG         # VELOCITY frame raw -> deg/s
PALM = 0.0001                             # 0.1 mm -> m
BOARDS = range(1, 9)

MODES = [(0x00, "idle"), (0x01, "position"), (0x02, "velocity"), (0x03, "torque"), (0x09, "forceIdle"),
         (0xA0, "hwFault")]
COMMANDS = [(7, "GET_CONTROL_MODE"), (9, "SET_CONTROL_MODE"), (20, "GET_ENCODER_POSITION"),
            (27, "POSITION_MOVE"), (28, "VELOCITY_MOVE"), (44, "SET_DESIRED_TORQUE"), (46, "STOP_TRAJECTORY"),
            (64, "SET_MIN_POSITION"), (66, "SET_MAX_POSITION"), (68, "SET_MAX_VELOCITY"),
            (73, "SET_BCAST_POLICY"), (86, "SET_VEL_TIMEOUT")]
REPLIES = [(7, "GET_CONTROL_MODE"), (20, "GET_ENCODER_POSITION")]


def torque_max(board):
    """TorqueMax of the board's joints: 8 Nm joints 0-3 (boards 1-2), 2 Nm joints 4-7 (boards 3-4); hand boards
    5-8 have no TorqueMax (SET_DESIRED_TORQUE scales joints 0-7 only), so their torque stays raw."""
    return {1: 8.0, 2: 8.0, 3: 2.0, 4: 2.0}.get(board)


def fmt(x):
    """Factors exactly (they are binary fractions or 0.1); ranges to 12 significant digits."""
    return repr(float(x)) if x != int(x) else str(int(x))


def fmt_range(x):
    return f"{x:.12g}"


class Sig:
    def __init__(self, name, start, length, signed, factor=1.0, unit="", mux=None, comment=None, values=None):
        self.name, self.start, self.length, self.signed = name, start, length, signed
        self.factor, self.unit, self.mux, self.comment, self.values = factor, unit, mux, comment, values

    def line(self, receivers):
        lo = -(1 << (self.length - 1)) if self.signed else 0
        hi = (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1
        mux = "" if self.mux is None else (" M" if self.mux == "M" else f" m{self.mux}")
        return (f' SG_ {self.name}{mux} : {self.start}|{self.length}@1{"-" if self.signed else "+"} '
                f'({fmt(self.factor)},0) [{fmt_range(lo * self.factor)}|{fmt_range(hi * self.factor)}] "{self.unit}" '
                f'{receivers}')


class Msg:
    def __init__(self, frame_id, name, dlc, tx, rx, signals, comment):
        self.id, self.name, self.dlc, self.tx, self.rx, self.signals, self.comment = (
            frame_id, name, dlc, tx, rx, signals, comment)


def polling_signals(board):
    tmax = torque_max(board)
    s = [Sig("cmd", 0, 7, False, mux="M", values=COMMANDS, comment="polling command, data[0] bits 0-6")]
    for c, name in COMMANDS:
        s.append(Sig(f"{name}_axis", 7, 1, False, mux=c, comment="axis of the board, data[0] bit 7"))
    s += [
        Sig("SET_CONTROL_MODE_mode", 8, 8, False, mux=9, values=MODES[:-1]),
        Sig("POSITION_MOVE_position", 8, 32, True, TICK_DEG, "deg", 27, "target, ticks (iCubDegree)"),
        Sig("POSITION_MOVE_speed", 40, 16, True, 0.1, "deg/s", 27, "average speed, 0.1 deg/s"),
        Sig("VELOCITY_MOVE_velocity", 8, 16, True, VM_VEL, "deg/s", 28, "2^8 * ticks/s / 1000"),
        Sig("VELOCITY_MOVE_acceleration", 24, 16, True, VM_ACC, "deg/s^2", 28, "2^8 * ticks/s^2 / 1e6, >= 1"),
        Sig("SET_DESIRED_TORQUE_torque", 8, 32, True, tmax / 32768.0 if tmax else 1.0, "Nm" if tmax else "",
            44, "Nm * 32768 / TorqueMax" if tmax else "raw (no TorqueMax for hand boards)"),
        Sig("SET_MIN_POSITION_position", 8, 32, True, TICK_DEG, "deg", 64, "ticks"),
        Sig("SET_MAX_POSITION_position", 8, 32, True, TICK_DEG, "deg", 66, "ticks"),
        Sig("SET_MAX_VELOCITY_velocity", 8, 16, True, 1.0, "deg/s", 68),
        Sig("SET_BCAST_POLICY_mask", 8, 32, False, 1.0, "", 73, "bit (type-1) enables periodic type"),
        Sig("SET_VEL_TIMEOUT_timeout", 8, 16, True, 1.0, "ms", 86, "velocity watchdog"),
    ]
    return s


def reply_signals():
    s = [Sig("cmd", 0, 7, False, mux="M", values=REPLIES)]
    for c, name in REPLIES:
        s.append(Sig(f"{name}_axis", 7, 1, False, mux=c))
    s += [
        Sig("GET_CONTROL_MODE_mode", 8, 8, False, mux=7, values=MODES),
        Sig("GET_ENCODER_POSITION_position", 8, 32, True, TICK_DEG, "deg", 20, "ticks"),
        Sig("GET_ENCODER_POSITION_speed", 40, 16, True, 1.0, "", 20, "raw; lancio fixes no scale for it"),
    ]
    return s


def messages():
    m = []
    for b in BOARDS:
        m.append(Msg(0x000 | b, f"POLL_TO_B{b}", 7, "HOST", f"BOARD{b}", polling_signals(b),
                     f"Polling command host -> board {b}; DLC 1 + payload (1..7): cantools needs "
                     "allow_truncated=True for commands shorter than 7 bytes."))
    for b in BOARDS:
        m.append(Msg(b << 4, f"POLL_REPLY_B{b}", 7, f"BOARD{b}", "HOST", reply_signals(),
                     f"Polling reply board {b} -> host; DLC 2 (control mode) or 7 (encoder position)."))
    for b in BOARDS:
        base = 0x100 | b << 4
        tmax = torque_max(b)
        tq = dict(factor=tmax / 32768.0, unit="Nm") if tmax else dict(factor=1.0, unit="")
        m.append(Msg(base | 1, f"B{b}_POSITION", 8, f"BOARD{b}", "HOST",
                     [Sig(f"position{a}", 32 * a, 32, True, TICK_DEG, "deg", comment="ticks") for a in (0, 1)],
                     f"Periodic joint positions of board {b}."))
        st = []
        for a in (0, 1):
            st += [Sig(f"fault{a}", 16 * a, 8, False), Sig(f"mode{a}", 16 * a + 8, 8, False, values=MODES)]
        st += [Sig("can_status", 32, 8, False), Sig("overflow", 40, 8, False), Sig("tx_errors", 48, 8, False),
               Sig("rx_errors", 56, 8, False)]
        m.append(Msg(base | 3, f"B{b}_STATUS", 8, f"BOARD{b}", "HOST", st,
                     f"Status of board {b}, on change and every 100 ms."))
        m.append(Msg(base | 7, f"B{b}_VELOCITY", 8, f"BOARD{b}", "HOST",
                     [Sig(f"velocity{a}", 16 * a, 16, True, FB_VEL, "deg/s", comment="raw * 1000/32 ticks/s")
                      for a in (0, 1)] +
                     [Sig(f"acceleration{a}", 32 + 16 * a, 16, True, comment="raw; lancio fixes no scale for it")
                      for a in (0, 1)],
                     f"Periodic joint velocities of board {b}."))
        m.append(Msg(base | 8, f"B{b}_TORQUE", 8, f"BOARD{b}", "HOST",
                     [Sig(f"torque{a}", 32 * a, 32, True, tq["factor"], tq["unit"]) for a in (0, 1)],
                     f"Periodic joint torques of board {b}, SET_DESIRED_TORQUE scale."))
    xyz = lambda: [Sig(n, 16 * i, 16, True, PALM, "m") for i, n in enumerate("xyz")]  # noqa: E731
    m.append(Msg(0x3E1, "PALM", 8, "TRACKER", "HOST", xyz() + [Sig("seq", 48, 16, False)],
                 "Palm centre, world frame (Y up), 0.1 mm units, once per control tick."))
    m.append(Msg(0x601, "HIL_TICK", 8, "HOST", "SIM",
                 [Sig("tick", 0, 32, False), Sig("dt_us", 32, 32, False, 1.0, "us")], "HIL lockstep tick."))
    m.append(Msg(0x602, "HIL_SIM_RESET", 4, "HOST", "SIM", [Sig("variant", 0, 32, False)],
                 "HIL: the simulator puts the arm back to its start state (noise reseeded with variant)."))
    m.append(Msg(0x6F2, "HIL_TICK_DONE", 4, "SIM", "HOST", [Sig("tick", 0, 32, False)], "HIL tick done."))
    m.append(Msg(0x6F3, "HIL_BALL", 7, "SIM", "HOST",
                 xyz() + [Sig("state", 48, 8, False, values=[(0, "held"), (1, "flying"), (2, "landed")])],
                 "HIL ball position and state."))
    m.append(Msg(0x6F4, "HIL_TRUTH", 6, "SIM", "HOST", xyz(), "HIL palm position without sensor noise."))
    boot_cmds = [(0xFF, "BOARD_INFO"), (4, "PING")]
    for b in BOARDS:
        m.append(Msg(0x700 | b, f"BOOT_TO_B{b}", 1, "HOST", f"BOARD{b}",
                     [Sig("command", 0, 8, False, values=boot_cmds)], f"Bootloader request host -> board {b}."))
    for b in BOARDS:
        m.append(Msg(0x700 | b << 4, f"BOOT_REPLY_B{b}", 5, f"BOARD{b}", "HOST",
                     [Sig("command", 0, 8, False, mux="M", values=boot_cmds),
                      Sig("BOARD_INFO_type", 8, 8, False, mux=0xFF, values=[(3, "4DC"), (4, "BLL"), (8, "2FOC")]),
                      Sig("BOARD_INFO_fw_major", 16, 8, False, mux=0xFF),
                      Sig("BOARD_INFO_fw_minor", 24, 8, False, mux=0xFF),
                      Sig("BOARD_INFO_build", 32, 8, False, mux=0xFF)],
                     f"Bootloader reply board {b} -> host: board info (DLC 5) or ping (DLC 1, no signals)."))
    return m


def render():
    out = ['VERSION "lancio 1"', "", "", "NS_ :", "\tNS_DESC_", "\tCM_", "\tBA_DEF_", "\tBA_", "\tVAL_",
           "\tBA_DEF_DEF_", "\tVAL_TABLE_", "\tSIG_VALTYPE_", "", "BS_:", "",
           "BU_: HOST " + " ".join(f"BOARD{b}" for b in BOARDS) + " TRACKER SIM", "", ""]
    msgs = messages()
    for msg in msgs:
        out.append(f"BO_ {msg.id} {msg.name}: {msg.dlc} {msg.tx}")
        out += [s.line(msg.rx) for s in msg.signals]
        out.append("")
    out.append("")
    out.append('CM_ "lancio iCub-like CAN protocol (docs/design.md, CAN protocol). '
               'Generated by common/tools/gen_dbc.py; checked against common/src/protocol.cpp by tests/common '
               'dbc_test. Little-endian; positions in ticks shown as deg (360/65536 deg per tick).";')
    for msg in msgs:
        out.append(f'CM_ BO_ {msg.id} "{msg.comment}";')
        out += [f'CM_ SG_ {msg.id} {s.name} "{s.comment}";' for s in msg.signals if s.comment]
    out.append('BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;')
    out.append('BA_DEF_DEF_ "GenMsgCycleTime" 0;')
    for msg in msgs:
        for s in msg.signals:
            if s.values:
                vals = " ".join(f'{v} "{n}"' for v, n in sorted(s.values, reverse=True))
                out.append(f"VAL_ {msg.id} {s.name} {vals} ;")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "lancio.dbc")
    with open(path, "w", newline="\n") as f:
        f.write(render())
