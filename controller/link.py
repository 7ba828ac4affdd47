"""Master side of the controller link, and the wire protocol (version 1). Standard library + numpy.

Protocol v1 (all little-endian). Every frame = 8-byte header + payload:

    header  "<2sBBI": magic b"PC", version 1, type, payload length (bytes, <= MAX_PAYLOAD)

    type 1 HELLO   master -> server  JSON {"protocol": 1, "config": {...}}
    type 2 READY   server -> master  JSON {"protocol": 1, "output_names": [...], "pid": ..., "info": {...}}
    type 3 STEP    master -> server  "<Q8d"  seq, t, y, v, a, p_P, p_N, T_P, T_N        (72 bytes)
    type 4 OUTPUT  server -> master  "<Q{n}d" seq, outputs aligned with output_names  (8 + 8 n bytes)
    type 5 ERROR   either way        "<Q" seq (0 if none) + UTF-8 one-line message
    type 6 BYE     master -> server  empty; the server closes and exits

The last output is always "compute_us", the server-side compute time of the step (µs).
A malformed frame (bad magic/version, oversized, wrong STEP size, unknown type, STEP before HELLO)
gets an ERROR frame and the server goes on serving. The server exits when the master closes the
connection, when the master's process disappears, or after an idle timeout. Both sides spin on a
non-blocking recv for a short time (spin_us) before falling back to poll() with a timeout.
"""
from __future__ import annotations

import json
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import weakref

import numpy as np

PROTOCOL_VERSION = 1
MAGIC = b"PC"
HEADER = struct.Struct("<2sBBI")
HELLO, READY, STEP, OUTPUT, ERROR, BYE = 1, 2, 3, 4, 5, 6
MSG_NAMES = {HELLO: "HELLO", READY: "READY", STEP: "STEP", OUTPUT: "OUTPUT", ERROR: "ERROR", BYE: "BYE"}
N_MEAS = 7
MEAS_NAMES = ("y", "v", "a", "p_P", "p_N", "T_P", "T_N")
STEP_FRAME = struct.Struct("<2sBBIQ8d")       # header + seq + t + 7 measurements
STEP_PAYLOAD = STEP_FRAME.size - HEADER.size  # 72
SEQ = struct.Struct("<Q")
MAX_PAYLOAD = 1 << 20
DEFAULT_SPIN_US = 200.0


_yield = getattr(os, "sched_yield", lambda: None)


class ControllerError(RuntimeError):
    """One-line error from the controller link: names the controller, what happened, simulated time."""


class ProtocolError(Exception):
    pass


class PeerClosed(Exception):
    pass


def frame(msg_type: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(MAGIC, PROTOCOL_VERSION, msg_type, len(payload)) + payload


def error_frame(seq: int, message: str) -> bytes:
    return frame(ERROR, SEQ.pack(seq) + message.encode("utf-8", "replace"))


def parse_address(address: str):
    """"unix:/path" or "tcp:host:port" -> (family, sockaddr)."""
    kind, _, rest = address.partition(":")
    if kind == "unix" and rest:
        return socket.AF_UNIX, rest
    if kind == "tcp":
        host, _, port = rest.rpartition(":")
        return socket.AF_INET, (host or "127.0.0.1", int(port))
    raise ValueError(f"bad address {address!r}: use unix:/path or tcp:host:port")


class FrameReader:
    """Reads whole frames from a non-blocking socket into a preallocated buffer: spin on recv for
    spin_ns, then poll() with a deadline. read() -> (type, payload memoryview) or raises
    TimeoutError / PeerClosed."""

    def __init__(self, sock: socket.socket, spin_us: float = DEFAULT_SPIN_US, size: int = 1 << 16):
        self.sock = sock
        self.buf = bytearray(size)
        self.view = memoryview(self.buf)
        self.n = 0                 # bytes held
        self.spin_ns = int(spin_us * 1000)
        self.poller = select.poll()
        self.poller.register(sock.fileno(), select.POLLIN | select.POLLERR | select.POLLHUP)

    def _fill(self, deadline: float):
        """Receive at least one more byte (or raise)."""
        sock = self.sock
        if self.n == len(self.buf):                   # grow for a large HELLO
            self.buf.extend(bytes(len(self.buf)))
            self.view = memoryview(self.buf)
        spin_end = time.perf_counter_ns() + self.spin_ns
        while True:
            try:
                k = sock.recv_into(self.view[self.n:])
            except (BlockingIOError, InterruptedError):
                if time.perf_counter_ns() < spin_end:
                    # yield: if the peer was scheduled on this very core, let it run now
                    _yield()
                    continue
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError
                self.poller.poll(min(remaining, 3600.0) * 1000.0)
                spin_end = 0
                continue
            except (ConnectionResetError, BrokenPipeError):
                raise PeerClosed from None
            if k == 0:
                raise PeerClosed
            self.n += k
            return

    def read(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while self.n < HEADER.size:
            self._fill(deadline)
        magic, version, msg_type, length = HEADER.unpack_from(self.buf, 0)
        if magic != MAGIC or version != PROTOCOL_VERSION or length > MAX_PAYLOAD:
            self.n = 0                                  # resynchronise: drop what we hold
            raise ProtocolError(f"malformed frame header (magic={bytes(magic)!r}, version={version}, "
                                f"length={length}); expected magic b'PC' version {PROTOCOL_VERSION}")
        end = HEADER.size + length
        while self.n < end:
            self._fill(deadline)
        if self.n == end:
            self.n = 0
            # per-step frames: a view into the buffer, valid until the next read()
            payload = self.view[HEADER.size:end] if msg_type in (STEP, OUTPUT) else bytes(self.view[HEADER.size:end])
        else:                                           # keep the rest (pipelined frames)
            payload = bytes(self.view[HEADER.size:end])
            rest = bytes(self.view[end:self.n])
            self.n = len(rest)
            self.buf[:self.n] = rest
        return msg_type, payload

    def discard(self):
        self.n = 0


def send_all(sock: socket.socket, data, timeout_s: float):
    """sendall for a non-blocking socket, with a deadline."""
    view = memoryview(data)
    deadline = time.monotonic() + timeout_s
    while view:
        try:
            k = sock.send(view)
            view = view[k:]
        except (BlockingIOError, InterruptedError):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError
            select.select([], [sock], [], remaining)
        except (ConnectionResetError, BrokenPipeError):
            raise PeerClosed from None


def _describe_exit(code):
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _cleanup(proc, tmpdir):
    if proc is not None and proc.poll() is None:
        proc.kill()
        try:
            proc.wait(1.0)
        except subprocess.TimeoutExpired:
            pass
    if tmpdir:
        shutil.rmtree(tmpdir, ignore_errors=True)


class ControllerLink:
    """Master side of one controller process. Use ControllerLink.start(config) (spawns
    `python -m controller.serve`) or ControllerLink.connect(address, config) (a running server).

        with ControllerLink.start(config) as link:
            out = link.step(t, meas)     # float64 array aligned with link.output_names
    """

    def __init__(self, sock, name, timeout_s, spin_us, proc=None, tmpdir=None, address=None):
        self.name = name
        self.timeout_s = float(timeout_s)
        self.proc = proc
        self._sock = sock
        self._tmpdir = tmpdir
        self.address = address
        self._reader = FrameReader(sock, spin_us)
        self._req = bytearray(STEP_FRAME.size)
        self._seq = 0
        self._closed = False
        self._t = None
        self.output_names: tuple = ()
        self.info: dict = {}
        self.remote_pid = None
        self._finalizer = weakref.finalize(self, _cleanup, proc, tmpdir)

    # ------------------------------------------------------------------ construction
    @classmethod
    def start(cls, config: dict, transport: str = "unix", timeout_s: float = 5.0,
              spin_us: float = DEFAULT_SPIN_US, server_spin_us: float = DEFAULT_SPIN_US,
              idle_timeout_s: float = 600.0, python: str | None = None,
              start_timeout_s: float = 60.0) -> "ControllerLink":
        """Spawn `python -m controller.serve` on a fresh Unix socket ("unix") or loopback TCP port
        ("tcp"), send the config and wait for READY. Raises ControllerError.

        timeout_s bounds each step's reply; start_timeout_s bounds the start-up (interpreter start,
        imports and the design), which on a loaded machine can take seconds."""
        name = str(config.get("name", config.get("controller", "controller")))
        if transport not in ("unix", "tcp"):
            raise ValueError("transport must be 'unix' or 'tcp'")
        tmpdir = tempfile.mkdtemp(prefix="ctl-")
        listen = f"unix:{os.path.join(tmpdir, 'ctl.sock')}" if transport == "unix" else "tcp:127.0.0.1:0"
        log_path = os.path.join(tmpdir, "stderr.log")
        pkg_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")  # the design's small linear algebra; threads only contend for cores
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        cmd = [python or sys.executable, "-m", "controller.serve", "--listen", listen,
               "--parent-pid", str(os.getpid()), "--idle-timeout", str(idle_timeout_s),
               "--spin-us", str(server_spin_us), "--remove-dir", tmpdir]
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL, env=env)

        def fail(what):
            _cleanup(proc, None)
            tail = ""
            try:
                with open(log_path, "rb") as fh:
                    lines = [ln for ln in fh.read().decode("utf-8", "replace").splitlines() if ln.strip()]
                if lines:
                    tail = f" (stderr: {lines[-1].strip()})"
            except OSError:
                pass
            shutil.rmtree(tmpdir, ignore_errors=True)
            return ControllerError(f"controller {name!r}: {what} at start{tail}")

        # wait for "LISTENING <address>" on stdout
        deadline = time.monotonic() + start_timeout_s
        line = b""
        fd = proc.stdout.fileno()
        while not line.endswith(b"\n"):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise fail(f"spawn timed out: no LISTENING line within {start_timeout_s} s")
            r, _, _ = select.select([fd], [], [], remaining)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    proc.wait(1.0)
                    raise fail(f"spawn failed: process ended ({_describe_exit(proc.poll())})")
                line += chunk
        proc.stdout.close()
        text = line.decode().strip()
        if not text.startswith("LISTENING "):
            raise fail(f"spawn failed: unexpected output {text!r}")
        address = text.split(" ", 1)[1]
        try:
            sock = cls._open(address, max(deadline - time.monotonic(), 0.1))
        except OSError as exc:
            raise fail(f"cannot connect to {address}: {exc}")
        link = cls(sock, name, timeout_s, spin_us, proc=proc, tmpdir=tmpdir, address=address)
        link._hello(config, start_timeout_s)
        return link

    @classmethod
    def connect(cls, address: str, config: dict, timeout_s: float = 5.0,
                spin_us: float = DEFAULT_SPIN_US) -> "ControllerLink":
        """Connect to a server started elsewhere (`python -m controller.serve --listen tcp:0.0.0.0:PORT`)."""
        name = str(config.get("name", config.get("controller", "controller")))
        try:
            sock = cls._open(address, timeout_s)
        except OSError as exc:
            raise ControllerError(f"controller {name!r}: cannot connect to {address}: {exc} at start") from None
        link = cls(sock, name, timeout_s, spin_us, address=address)
        link._hello(config)
        return link

    @staticmethod
    def _open(address, timeout_s):
        family, sockaddr = parse_address(address)
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        sock.connect(sockaddr)
        if family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        return sock

    def _hello(self, config, timeout_s: float | None = None):
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        try:
            payload = json.dumps({"protocol": PROTOCOL_VERSION, "config": config}).encode()
        except (TypeError, ValueError) as exc:
            self._abort()
            raise ControllerError(f"controller {self.name!r}: config is not JSON-able ({exc}) at start") from None
        try:
            send_all(self._sock, frame(HELLO, payload), timeout_s)
            msg_type, body = self._reader.read(timeout_s)
        except Exception as exc:
            raise self._failure(exc, "configuration") from None
        if msg_type == ERROR:
            msg = bytes(body[SEQ.size:]).decode("utf-8", "replace")
            self._abort()
            raise ControllerError(f"controller {self.name!r}: configuration rejected: {msg} at start")
        if msg_type != READY:
            self._abort()
            raise ControllerError(f"controller {self.name!r}: expected READY, got message type {msg_type} at start")
        info = json.loads(bytes(body).decode())
        self.output_names = tuple(info["output_names"])
        self.remote_pid = info.get("pid")
        self.info = info.get("info", {})
        self._n_out = len(self.output_names)
        self._reply_size = SEQ.size + 8 * self._n_out

    # ------------------------------------------------------------------ properties
    @property
    def pid(self):
        """OS process id of the controller (the spawned process, or the server's own report)."""
        return self.proc.pid if self.proc is not None else self.remote_pid

    def _when(self):
        return "at start" if self._t is None else f"at t={self._t:.6g} s"

    def _abort(self):
        self._closed = True
        try:
            self._sock.close()
        except OSError:
            pass
        self._finalizer()

    def _failure(self, exc, doing) -> ControllerError:
        """Map a low-level exception to a one-line ControllerError and tear the link down."""
        when = "at start" if doing == "configuration" else self._when()
        if isinstance(exc, PeerClosed):
            what = "connection closed by the controller"
            if self.proc is not None:
                try:
                    self.proc.wait(min(self.timeout_s, 1.0))
                except subprocess.TimeoutExpired:
                    pass
                if self.proc.poll() is not None:
                    what = f"process died ({_describe_exit(self.proc.poll())})"
        elif isinstance(exc, TimeoutError):
            what = f"no reply within {self.timeout_s} s"
            if self.proc is not None and self.proc.poll() is not None:
                what = f"process died ({_describe_exit(self.proc.poll())})"
        elif isinstance(exc, ProtocolError):
            what = f"protocol error: {exc}"
        else:
            what = f"{type(exc).__name__}: {exc}"
        self._abort()
        return ControllerError(f"controller {self.name!r} (pid {self.pid}): {what} during {doing} {when}")

    # ------------------------------------------------------------------ per step
    def step(self, t: float, meas, out: np.ndarray | None = None) -> np.ndarray:
        """Send (t, meas = [y, v, a, p_P, p_N, T_P, T_N]) and return the outputs (float64 array aligned
        with output_names; written into `out` if given)."""
        if self._closed:
            raise ControllerError(f"controller {self.name!r}: link is closed {self._when()}")
        self._t = t
        self._seq += 1
        seq = self._seq
        m = meas
        try:
            STEP_FRAME.pack_into(self._req, 0, MAGIC, PROTOCOL_VERSION, STEP, STEP_PAYLOAD, seq, t,
                                 m[0], m[1], m[2], m[3], m[4], m[5], m[6])
        except (struct.error, IndexError, TypeError) as exc:
            raise ControllerError(f"controller {self.name!r}: bad measurement vector ({exc}) {self._when()}") from None
        try:
            send_all(self._sock, self._req, self.timeout_s)
            msg_type, body = self._reader.read(self.timeout_s)
        except Exception as exc:
            raise self._failure(exc, "step") from None
        if msg_type == OUTPUT and len(body) == self._reply_size:
            if SEQ.unpack_from(body, 0)[0] != seq:
                raise self._failure(ProtocolError(f"reply for step {SEQ.unpack_from(body, 0)[0]}, expected {seq}"), "step")
            if out is None:
                return np.frombuffer(body, dtype="<f8", count=self._n_out, offset=SEQ.size).copy()
            out[:] = np.frombuffer(body, dtype="<f8", count=self._n_out, offset=SEQ.size)
            return out
        if msg_type == ERROR:
            msg = bytes(body[SEQ.size:]).decode("utf-8", "replace")
            raise ControllerError(f"controller {self.name!r} (pid {self.pid}): error frame: {msg} {self._when()}")
        raise self._failure(ProtocolError(f"unexpected reply type {msg_type} of {len(body)} bytes"), "step")

    def send_raw(self, data: bytes):
        """Testing aid: send arbitrary bytes, return (type, payload bytes) of the next frame."""
        send_all(self._sock, data, self.timeout_s)
        msg_type, body = self._reader.read(self.timeout_s)
        return msg_type, bytes(body)

    # ------------------------------------------------------------------ shutdown
    def close(self, timeout_s: float = 2.0):
        """Send BYE, close the socket, reap the process (kill it if it does not leave in timeout_s)."""
        if not self._closed:
            self._closed = True
            try:
                send_all(self._sock, frame(BYE), 0.5)
            except Exception:
                pass
            try:
                self._sock.close()
            except OSError:
                pass
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
        self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
