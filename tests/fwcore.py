"""Test helper: the C firmware core (src/tensegrity_hw/firmware) built for this machine and
loaded with ctypes, behind the interface of the Python reference firmware
(:class:`tensegrity_hw.firmware.Firmware`): ``receive(bytes) -> bytes``, ``tick(dt [s]) ->
bytes``, ``lengths`` / ``targets`` [m], ``faults``, ``commands``.

The library is ``make -C src/tensegrity_hw/firmware host`` (the system C compiler, ``cc``):
the same core/tfw.c and core/tproto.c as the ARM image, plus the simulated plant the QEMU
build uses (core/plant_sim.c), so "lengths" are the plant's, reached through the PWM pulse
the firmware writes (1.19 um per timer count)."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE_DIR = ROOT / "src" / "tensegrity_hw" / "firmware"
LIBRARY = FIRMWARE_DIR / "build" / "host" / "libtfwcore.so"
NM = 1e9  #: nanometres per metre (the core's length unit)
ACTUATOR_FAULTS = 0x3F
ESTOP = 1 << 10

_lib: ctypes.CDLL | None = None


class NotInCCore(TypeError):
    """A Python-firmware option the C core does not have (an IMU, a physics plant, link
    fault injection): a scenario that needs it cannot run on the C core."""


class CoreBuildError(RuntimeError):
    """The host build of the C core failed (its compiler output is the message)."""


def build() -> Path:
    """``make host`` (incremental); the path of the shared library."""
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        raise CoreBuildError("no C compiler (cc): apt-get install gcc")
    r = subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR), "host"], capture_output=True,
                       text=True)
    if r.returncode:
        raise CoreBuildError(r.stdout + r.stderr)
    return LIBRARY


def lib() -> ctypes.CDLL:
    global _lib
    if _lib is None:
        L = ctypes.CDLL(str(build()))
        P, u8, u16, u32, u64, sz = (ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint16,
                                    ctypes.c_uint32, ctypes.c_uint64, ctypes.c_size_t)
        buf = ctypes.c_char_p
        sigs = {
            "tfwh_new": (P, [u8, u8, u8, u8]),
            "tfwh_free": (None, [P]),
            "tfwh_receive": (sz, [P, buf, sz, buf, sz]),
            "tfwh_tick": (sz, [P, u64, buf, sz]),
            "tfwh_set_estop": (None, [P, ctypes.c_int]),
            "tfwh_set_battery": (None, [P, u16]),
            "tfwh_actuator_fault": (None, [P, ctypes.c_int]),
            "tfwh_jam": (None, [P, ctypes.c_int, ctypes.c_int]),
            "tfwh_break_sensor": (None, [P, ctypes.c_int]),
            "tfwh_faults": (u16, [P]),
            "tfwh_commands": (u32, [P]),
            "tfwh_moving": (u8, [P]),
            "tfwh_now_us": (u64, [P]),
            "tfwh_lengths": (None, [P, ctypes.POINTER(ctypes.c_int32)]),
            "tfwh_targets": (None, [P, ctypes.POINTER(ctypes.c_int32)]),
            "tfwh_pulses": (None, [P, ctypes.POINTER(ctypes.c_uint32)]),
            "tfwh_decoder_counters": (None, [P, ctypes.POINTER(ctypes.c_uint32)]),
            "tfwh_crc16": (u16, [buf, sz]),
            "tfwh_encode": (sz, [u8, u16, buf, u16, buf]),
            "tfwh_state_payload": (None, [u32, ctypes.POINTER(ctypes.c_uint16), u8, u16, u16, u8,
                                          ctypes.POINTER(ctypes.c_int16), buf]),
            "tfwh_check_frame": (ctypes.c_int, [buf, sz, ctypes.POINTER(u8),
                                                ctypes.POINTER(u16)]),
        }
        for name, (res, args) in sigs.items():
            f = getattr(L, name)
            f.restype, f.argtypes = res, args
        _lib = L
    return _lib


def crc16(data: bytes) -> int:
    return int(lib().tfwh_crc16(data, len(data)))


def encode(msg_type: int, seq: int, payload: bytes) -> bytes:
    out = ctypes.create_string_buffer(8 + len(payload) + 2)
    n = lib().tfwh_encode(msg_type, seq, payload, len(payload), out)
    return out.raw[:n]


def state_payload(time_ms: int, lengths: tuple[int, ...], moving: int, faults: int,
                  battery_mv: int, imu_valid: int, accel_mg: tuple[int, int, int]) -> bytes:
    out = ctypes.create_string_buffer(28)
    lib().tfwh_state_payload(time_ms, (ctypes.c_uint16 * 6)(*lengths), moving, faults,
                             battery_mv, imu_valid, (ctypes.c_int16 * 3)(*accel_mg), out)
    return out.raw


def check_frame(frame: bytes) -> tuple[int, int, int]:
    """The C firmware's verdict on one frame: (NACK code or 0, type, seq); code -1 when the
    decoder finds no good-CRC frame."""
    t, s = ctypes.c_uint8(), ctypes.c_uint16()
    code = lib().tfwh_check_frame(frame, len(frame), ctypes.byref(t), ctypes.byref(s))
    return int(code), t.value, s.value


class CFirmware:
    """The C core with its simulated plant, driven like ``tensegrity_hw.firmware.Firmware``
    (same constructor defaults: firmware 1.1.0, 50 Hz STATE, battery 7.4 V, all actuators at
    200 mm). Setting ``faults`` maps onto the board's inputs: a new bit 0-5 is an
    over-current report of that actuator, ESTOP the emergency-stop switch pressed (clearing
    it: released); other bits are the firmware's own and cannot be set."""

    def __init__(self, firmware: tuple[int, int, int] = (1, 1, 0), state_rate: float = 50.0,
                 **options):
        if options:
            raise NotInCCore(f"the C core has no {', '.join(sorted(options))} option")
        self._lib = lib()
        self._h = self._lib.tfwh_new(*firmware, int(state_rate))
        if not self._h:
            raise MemoryError("tfwh_new")

    def __del__(self):
        if getattr(self, "_h", None):
            self._lib.tfwh_free(self._h)
            self._h = None

    def _out(self, cap: int):
        return ctypes.create_string_buffer(cap)

    def receive(self, data: bytes) -> bytes:
        """Bytes from the host at the current time; the reply bytes."""
        cap = 2 * len(data) + 4096
        out = self._out(cap)
        n = self._lib.tfwh_receive(self._h, bytes(data), len(data), out, cap)
        if n > cap:
            raise RuntimeError("reply larger than the output buffer")
        return out.raw[:n]

    def tick(self, dt: float) -> bytes:
        """``dt`` seconds pass (rounded to the microsecond); the STATE frames due."""
        cap = 4096
        out = self._out(cap)
        n = self._lib.tfwh_tick(self._h, round(dt * 1e6), out, cap)
        if n > cap:
            raise RuntimeError("reply larger than the output buffer")
        return out.raw[:n]

    def _array(self, fn, ctype=ctypes.c_int32, n=6) -> list:
        a = (ctype * n)()
        fn(self._h, a)
        return list(a)

    @property
    def lengths(self) -> list[float]:
        return [x / NM for x in self._array(self._lib.tfwh_lengths)]

    @property
    def targets(self) -> list[float]:
        return [x / NM for x in self._array(self._lib.tfwh_targets)]

    @property
    def pulses(self) -> list[int]:
        """The six PWM compare values [84 MHz timer counts]."""
        return self._array(self._lib.tfwh_pulses, ctypes.c_uint32)

    @property
    def now(self) -> float:
        return self._lib.tfwh_now_us(self._h) / 1e6

    @property
    def commands(self) -> int:
        return int(self._lib.tfwh_commands(self._h))

    @property
    def decoder_counters(self) -> dict[str, int]:
        c = self._array(self._lib.tfwh_decoder_counters, ctypes.c_uint32, 3)
        return {"crc_errors": c[0], "discarded": c[1], "timeouts": c[2]}

    def moving_mask(self) -> int:
        return int(self._lib.tfwh_moving(self._h))

    @property
    def faults(self) -> int:
        return int(self._lib.tfwh_faults(self._h))

    @faults.setter
    def faults(self, value: int) -> None:
        old = self.faults
        own = (value ^ old) & ~(ACTUATOR_FAULTS | ESTOP)
        if own or (old & ~value & ACTUATOR_FAULTS):
            raise ValueError(f"faults 0x{value:04x}: only actuator faults (set) and ESTOP "
                             "come from the board's inputs")
        for i in range(6):
            if value & ~old & (1 << i):
                self._lib.tfwh_actuator_fault(self._h, i)
        if (value ^ old) & ESTOP:
            self._lib.tfwh_set_estop(self._h, 1 if value & ESTOP else 0)

    def set_estop(self, pressed: bool) -> None:
        self._lib.tfwh_set_estop(self._h, 1 if pressed else 0)

    def set_battery(self, volts: float) -> None:
        self._lib.tfwh_set_battery(self._h, round(volts * 1000))

    def break_sensor(self, actuator: int) -> None:
        """Fault injection: the actuator's (0..5) position feedback reads 0 from now on."""
        self._lib.tfwh_break_sensor(self._h, actuator)

    def jam(self, actuator: int, jammed: bool = True) -> None:
        """Fault injection: the plant's actuator (0..5) stops following its PWM pulse."""
        self._lib.tfwh_jam(self._h, actuator, 1 if jammed else 0)


# ---- the ARM image in QEMU ------------------------------------------------------------------
EMU_ELF = FIRMWARE_DIR / "build" / "arm" / "tensegrity_fw_emu.elf"
TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm")
INSTALL = ("sudo apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm "
           "(or `make firmware-tools` as root)")
SYSCLK_HZ = 168_000_000  #: the emulated core clock (QEMU netduinoplus2), SysTick's clock


def missing_tools() -> list[str]:
    return [t for t in TOOLS if shutil.which(t) is None]


def build_arm() -> Path:
    """``make firmware`` in the firmware folder (incremental); the QEMU image."""
    r = subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR), "firmware"], capture_output=True,
                       text=True)
    if r.returncode:
        raise CoreBuildError(r.stdout + r.stderr)
    return EMU_ELF


#: util-linux's setpriv gives QEMU a parent-death signal: no QEMU outlives the test process
DIE_WITH_PARENT = ["setpriv", "--pdeathsig", "KILL", "--"] if shutil.which("setpriv") else []


class Qemu:
    """``qemu-system-arm -M netduinoplus2`` running the emulator image: USART1 (the
    Bluetooth UART) on a pty (``path``), USART2 (the debug console) into ``debug_log``.
    ``icount``: QEMU's -icount shift ("auto": virtual time tracks real time, no lost
    ticks; "0": one instruction per virtual nanosecond, for instruction counts)."""

    def __init__(self, debug_log: Path, icount: str = "auto", elf: Path = EMU_ELF,
                 timeout: float = 15.0):
        import re
        import select
        import threading
        import time

        self.debug_log = Path(debug_log)
        self.proc = subprocess.Popen(
            [*DIE_WITH_PARENT, "qemu-system-arm", "-M", "netduinoplus2", "-kernel", str(elf), "-display", "none",
             "-monitor", "none", "-serial", "pty", "-serial", f"file:{self.debug_log}",
             "-icount", f"shift={icount}"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + timeout
        line = ""
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.proc.stdout], [], [], 0.2)
            if r:
                line = self.proc.stdout.readline()
                m = re.search(r"(/dev/pts/\d+)", line)
                if m:
                    self.path = m.group(1)
                    self.output: list[str] = [line]
                    # keep reading what QEMU prints, so a full pipe never blocks it
                    threading.Thread(target=self._drain, daemon=True).start()
                    return
                if not line:
                    break
        self.close()
        raise RuntimeError(f"QEMU did not give its pty: {line!r}")

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)

    def debug_lines(self) -> list[str]:
        return self.debug_log.read_text(errors="replace").splitlines() \
            if self.debug_log.exists() else []

    def status(self) -> dict[str, int]:
        """The last once-a-second status line of the firmware (key=value integers)."""
        lines = [ln for ln in self.debug_lines() if ln.startswith("fw t_ms=")]
        if not lines:
            return {}
        return {k: int(v) for k, v in (kv.split("=") for kv in lines[-1].split()[1:])}

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

