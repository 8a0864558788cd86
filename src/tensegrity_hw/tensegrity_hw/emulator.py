"""``ros2 run tensegrity_hw stm32_emulator``: the firmware side of the protocol on a real
serial device (a pty pair) or a TCP port, standing in for the physical robot.

It prints the device to connect to (``/dev/pts/N`` or ``socket://127.0.0.1:PORT``).
Fault injection: ``--drop P`` (drop each outgoing frame with probability P), ``--corrupt
P`` (flip one byte of an outgoing frame), ``--garbage P`` (insert random bytes before a
frame), ``--delay-ms D`` (hold outgoing bytes D ms), ``--disconnect-after S`` (hang up
after S seconds), ``--drop-type T`` (drop every outgoing frame of type T, e.g. ACK),
``--deaf-to T`` (host frames of type T never reach the firmware), ``--lose-first T`` (the
first of them does not, its retries do), ``--broken-sensor N``
(STATE reports 0 mm for actuator AN); SIGUSR1 hangs up at once; SIGHUP restarts the
firmware with the link up (a brown-out of the board while its serial bridge stays
powered: the clock from 0, every actuator held where it is, as board/main.c boots). ``--reconnectable`` (TCP)
keeps listening after a hang-up. ``--twin`` backs the actuators and the IMU
with the PyBullet twin, so the whole campaign runs through the serial link; SIGUSR2 then
stands for the operator putting the robot back on ``--start-face`` (the twin is reset
and settled, the actuators homed to 200 mm). ``--physics`` picks the twin's engine;
``--hidden-robot FILE`` makes the twin a robot whose truth only this process knows
(:mod:`.hidden_robot`): each placement -- the first and every SIGUSR2 -- draws that trial's
actuation factor and slope from it. ``--operator-socket PATH`` opens the placement
channel (:mod:`.placement`) through which a program playing the operator (``sim_operator``)
puts the twin on the face hw_node's prompt asks for.
"""
from __future__ import annotations

import argparse
import os
import random
import select
import signal
import socket
import sys
import termios
import time
import tty
from collections import deque

from tensegrity_msgs_py.parameters import ACTUATOR_REST_LENGTH
from tensegrity_msgs_py.robot import robot_description
from tensegrity_msgs_py.symmetry import DEFAULT_START_FACE
from tensegrity_sim.config import RESET_SETTLE_TIMEOUT, SimConfig
from tensegrity_sim.registry import DEFAULT_ENGINE, ENGINE_NAMES
from tensegrity_sim.twin import make_twin

from . import protocol
from .firmware import MAX_SPEED, Firmware, TwinPlant
from .hidden_robot import HiddenRobot, HiddenRobotError
from .placement import PlacementServer, handle_request


class Link:
    """A pty pair (the host opens the slave path) or one TCP client."""

    def __init__(self, tcp_port: int | None = None):
        self.server: socket.socket | None = None
        self.conn: socket.socket | None = None
        self.master: int | None  # the pty's master fd; None for TCP and after hang_up()
        if tcp_port is None:
            self.master, slave = os.openpty()
            tty.setraw(slave)
            attrs = termios.tcgetattr(slave)
            attrs[3] &= ~termios.ECHO
            termios.tcsetattr(slave, termios.TCSANOW, attrs)
            self.path = os.ttyname(slave)
            self._slave = slave  # keep open so the pty survives until the host opens it
            os.set_blocking(self.master, False)
        else:
            self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.server.bind(("127.0.0.1", tcp_port))  # loopback only
            self.server.listen(1)
            self.server.setblocking(False)
            self.path = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
            self.master = None

    def fileno(self):
        if self.server is not None:
            return self.conn.fileno() if self.conn else self.server.fileno()
        return self.master

    def accept(self) -> None:
        if self.server is not None and self.conn is None:
            try:
                self.conn, _ = self.server.accept()
                self.conn.setblocking(False)
            except BlockingIOError:
                pass

    def read(self) -> bytes:
        try:
            if self.server is not None:
                if self.conn is None:
                    return b""
                data = self.conn.recv(4096)
                if not data:
                    self.conn.close()
                    self.conn = None
                return data
            assert self.master is not None  # a pty link is read only until hang_up()
            return os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            return b""

    def write(self, data: bytes) -> None:
        try:
            if self.server is not None:
                if self.conn is not None:
                    self.conn.sendall(data)
            else:
                assert self.master is not None  # a pty link is written only until hang_up()
                os.write(self.master, data)
        except (BlockingIOError, OSError):
            pass

    def hang_up(self) -> None:
        if self.server is not None:
            if self.conn is not None:
                self.conn.close()
                self.conn = None
        else:
            assert self.master is not None  # a pty link hangs up once
            for fd in (self.master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self.master = None


class LinkFaults:
    """The emulator's injected link faults, applied to each outgoing frame in turn: whole
    message types dropped, random drops, flipped bits, leading garbage, a fixed delay."""

    def __init__(self, args):
        self.args = args
        self.rng = random.Random(args.seed)
        self.drop_types = {int(protocol.MsgType[t]) for t in args.drop_type}

    def frames(self, out: bytes, now: float) -> list[tuple[float, bytes]]:
        """(send time, frame) of what reaches the wire of the firmware's output ``out``."""
        a, rng = self.args, self.rng
        sent = []
        for f in protocol.split_frames(out):
            if protocol.frame_type(f) in self.drop_types or rng.random() < a.drop:
                continue
            if a.corrupt and rng.random() < a.corrupt:
                b = bytearray(f)
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                f = bytes(b)
            if a.garbage and rng.random() < a.garbage:
                f = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 16))) + f
            sent.append((now + a.delay_ms / 1000.0, f))
        return sent


def _build(args):
    """(physics or None, plant or None, firmware) as the arguments ask."""
    args.trials = iter(HiddenRobot.load(args.hidden_robot).trials()) if args.hidden_robot else None
    plant = None
    physics = None
    if args.twin:

        values = next(args.trials) if args.trials is not None else {}
        physics = make_twin(SimConfig(start_face=args.start_face, physics=args.physics, **values))
        physics.settle(RESET_SETTLE_TIMEOUT)
        plant = TwinPlant(physics)
    return physics, plant, _firmware(args, plant)


def _firmware(args, plant) -> Firmware:
    return Firmware(imu=args.imu or args.twin, state_rate=args.state_rate, plant=plant,
                    wobble=args.wobble,
                    deaf_to=frozenset(int(protocol.MsgType[t]) for t in args.deaf_to),
                    lose_first=frozenset(int(protocol.MsgType[t]) for t in args.lose_first),
                    broken_sensor=args.broken_sensor - 1 if args.broken_sensor else None)


def _restart(args, plant, fw: Firmware) -> Firmware:
    """The firmware restarts (SIGHUP) with the link up: a new one on the same actuators,
    its clock from 0, no faults, no host session, each actuator held at its reading (as
    tfw_init does at boot)."""
    new = _firmware(args, plant)
    new.lengths = list(plant.lengths()) if plant is not None else list(fw.lengths)
    new.targets = list(new.lengths)
    if plant is not None:
        plant.set_targets({i: (L, MAX_SPEED) for i, L in enumerate(new.lengths)})
    print("firmware restarted", flush=True)
    return new


def _place(args, physics, plant, fw, face: str | None = None) -> None:
    """The operator puts the robot on ``face`` (default: back on its start face, SIGUSR2):
    the hidden robot's next trial, if there is one."""
    face = face or args.start_face
    if args.trials is not None:
        physics.reconfigure(next(args.trials))
    physics.reset(face)
    physics.settle(RESET_SETTLE_TIMEOUT)
    fw.lengths = list(plant.lengths())
    fw.targets = [ACTUATOR_REST_LENGTH] * len(fw.targets)
    print(f"operator placed the robot on {face}", flush=True)


def _operator_channel(args, physics, plant, state: dict) -> PlacementServer | None:
    """The placement channel of ``--operator-socket`` (placement.py), and its handler in
    ``state['handle']``: a placement resets the firmware tick's clock (``state['placed']``)."""
    if not args.operator_socket:
        return None
    server = PlacementServer(args.operator_socket)
    faces = frozenset(robot_description().face_names())

    def place(face: str) -> None:
        _place(args, physics, plant, state["fw"], face)
        state["placed"] = True

    state["handle"] = lambda line: handle_request(line, place, lambda: physics.observe().face, faces)
    return server


def run(args) -> int:
    physics, plant, fw = _build(args)
    faults = LinkFaults(args)
    channel_state: dict = {"fw": fw, "placed": False}
    channel = _operator_channel(args, physics, plant, channel_state)  # open when the path is out
    link = Link(args.tcp)
    print(link.path, flush=True)
    hang = {"now": False, "place": False, "restart": False}
    signal.signal(signal.SIGUSR1, lambda *_: hang.__setitem__("now", True))
    signal.signal(signal.SIGUSR2, lambda *_: hang.__setitem__("place", True))
    signal.signal(signal.SIGHUP, lambda *_: hang.__setitem__("restart", True))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    outq: deque[tuple[float, bytes]] = deque()
    t0 = last = time.monotonic()
    period = 0.005
    try:
        while True:
            now = time.monotonic()
            if hang["now"] or (args.disconnect_after and now - t0 > args.disconnect_after):
                print("hanging up", flush=True)
                link.hang_up()
                hang["now"] = False
                if not (args.reconnectable and link.server is not None):
                    time.sleep(args.linger)
                    return 0
                t0 = float("inf") if not args.disconnect_after else now  # serve the next client
                args.disconnect_after = 0.0
            if hang["restart"]:
                hang["restart"] = False
                fw = channel_state["fw"] = _restart(args, plant, fw)
            if hang["place"] and physics is not None:
                hang["place"] = False
                _place(args, physics, plant, fw)
                last = time.monotonic()
            if channel is not None:
                channel.poll(channel_state["handle"])
                if channel_state["placed"]:
                    channel_state["placed"] = False
                    last = time.monotonic()
            link.accept()
            fd = link.fileno()
            watched = ([fd] if fd is not None else []) + (channel.filenos() if channel else [])
            r, _, _ = select.select(watched, [], [], period) if watched else ([], [], [])
            out = fw.receive(link.read()) if fd is not None and fd in r else b""
            now = time.monotonic()
            out += fw.tick(now - last)
            last = now
            if out:
                outq.extend(faults.frames(out, now))
            while outq and outq[0][0] <= now:
                link.write(outq.popleft()[1])
    except KeyboardInterrupt:
        return 0
    finally:
        if channel is not None:
            channel.close()
        if physics is not None:
            physics.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="stm32_emulator", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tcp", type=int, help="listen on 127.0.0.1:PORT instead of a pty (0 = any)")
    ap.add_argument("--imu", action="store_true", help="report a (level) IMU")
    ap.add_argument("--wobble", action="store_true",
                    help="the IMU never reads still (a robot that keeps rocking on its face)")
    ap.add_argument("--twin", action="store_true", help="back actuators and IMU by the twin")
    ap.add_argument("--physics", choices=tuple(ENGINE_NAMES), default=DEFAULT_ENGINE,
                    help=f"the twin's physics engine (default {DEFAULT_ENGINE})")
    ap.add_argument("--hidden-robot", metavar="FILE",
                    help="the twin is this robot (YAML: its fixed values and trial-level "
                         "spreads, docs/calibration.md); each placement draws a trial")
    ap.add_argument("--operator-socket", metavar="PATH",
                    help="twin: listen on this Unix socket for a program playing the operator "
                         "(place FACE, face: tensegrity_hw.placement; ros2 run tensegrity_hw "
                         "sim_operator)")
    ap.add_argument("--start-face", default=DEFAULT_START_FACE,
                    help=f"twin start face (default {DEFAULT_START_FACE})")
    ap.add_argument("--state-rate", type=float, default=50.0, help="STATE rate [Hz] (>= 20)")
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--corrupt", type=float, default=0.0)
    ap.add_argument("--garbage", type=float, default=0.0)
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--disconnect-after", type=float, default=0.0)
    ap.add_argument("--linger", type=float, default=0.5, help="seconds to stay after hanging up")
    ap.add_argument("--reconnectable", action="store_true",
                    help="TCP: after hanging up, accept the next connection (reconnect tests)")
    ap.add_argument("--seed", type=int, default=0)
    types = [t.name for t in protocol.MsgType]
    ap.add_argument("--drop-type", action="append", default=[], choices=types,
                    help="drop every outgoing frame of this type (repeatable)")
    ap.add_argument("--deaf-to", action="append", default=[], choices=types,
                    help="host frames of this type never reach the firmware (repeatable)")
    ap.add_argument("--lose-first", action="append", default=[], choices=types,
                    help="the first host frame of this type never reaches the firmware, its "
                         "retries do (repeatable)")
    ap.add_argument("--broken-sensor", type=int, default=0, choices=range(1, 7),
                    help="STATE reports a length of 0 mm for this actuator (1-6)")
    args = ap.parse_args([a for a in (argv if argv is not None else sys.argv[1:])
                          if a != "--ros-args"])
    if args.state_rate < 20:
        ap.error("--state-rate must be >= 20 Hz (protocol)")
    if args.operator_socket and not args.twin:
        ap.error("--operator-socket needs --twin (it places the twin)")
    if args.hidden_robot and not args.twin:
        ap.error("--hidden-robot needs --twin (the twin is the hidden robot)")
    if args.hidden_robot:
        try:
            HiddenRobot.load(args.hidden_robot)
        except HiddenRobotError as e:
            ap.error(str(e))
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
