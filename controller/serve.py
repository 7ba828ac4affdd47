"""Controller process: `python -m controller.serve --listen unix:/path | tcp:HOST:PORT`.

Hosts one controller configured by the master's HELLO frame (protocol in controller/link.py,
docs/controller.md). Prints "LISTENING <address>" on stdout once bound (TCP port 0 -> the chosen
port). Binds to a Unix socket or loopback unless told otherwise (--listen tcp:0.0.0.0:PORT).
Serves one session and exits (--forever: one session after another). Exits when the master closes
the connection, when --parent-pid disappears, or after --idle-timeout seconds without a frame.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import struct
import sys
import tempfile
import time

from .link import (BYE, HELLO, MAGIC, MSG_NAMES, OUTPUT, PROTOCOL_VERSION, READY, SEQ, STEP,
                   STEP_PAYLOAD, FrameReader, PeerClosed, ProtocolError, error_frame, frame, parse_address,
                   send_all)

STEP_BODY = struct.Struct("<Q8d")
SEND_TIMEOUT_S = 5.0
POLL_CHUNK_S = 0.5


def _set_parent_death_signal():
    """Linux: get SIGTERM when the parent dies (belt and braces beside the --parent-pid watch)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


class Session:
    def __init__(self, conn: socket.socket, spin_us: float, idle_timeout_s: float, parent_pid: int | None):
        self.conn = conn
        self.reader = FrameReader(conn, spin_us)
        self.idle_timeout_s = idle_timeout_s
        self.parent_pid = parent_pid
        self.ctl = None
        self.out_struct = None
        self.out_buf = None

    def parent_gone(self) -> bool:
        return self.parent_pid is not None and os.getppid() != self.parent_pid

    def send(self, data):
        send_all(self.conn, data, SEND_TIMEOUT_S)

    def hello(self, body: bytes):
        if self.ctl is not None:
            self.send(error_frame(0, "HELLO: controller already configured"))
            return
        try:
            msg = json.loads(body.decode("utf-8"))
            if not isinstance(msg, dict) or msg.get("protocol") != PROTOCOL_VERSION or "config" not in msg:
                raise ValueError(f"HELLO must be {{'protocol': {PROTOCOL_VERSION}, 'config': {{...}}}}")
            from .factory import build_controller
            ctl, info = build_controller(msg["config"])
            from .estimators import with_estimator
            ctl = with_estimator(ctl, msg["config"])  # v, a estimated from y (sensors.measured)
        except Exception as exc:
            text = " ".join(str(exc).split())
            self.send(error_frame(0, f"{type(exc).__name__}: {text}"))
            return
        names = tuple(ctl.output_names) + ("compute_us",)
        self.ctl = ctl
        n = len(names)
        self.out_struct = struct.Struct(f"<2sBBIQ{n}d")
        self.out_buf = bytearray(self.out_struct.size)
        self.out_len = SEQ.size + 8 * n
        reply = {"protocol": PROTOCOL_VERSION, "output_names": list(names), "pid": os.getpid(), "info": info}
        self.send(frame(READY, json.dumps(reply).encode()))

    def run(self):
        """Serve frames until BYE, EOF, parent death or idle timeout. Returns a reason string."""
        reader = self.reader
        idle_since = time.monotonic()
        step_body = STEP_BODY
        perf = time.perf_counter_ns
        while True:
            try:
                msg_type, body = reader.read(POLL_CHUNK_S)
            except TimeoutError:
                if self.parent_gone():
                    return "parent process gone"
                if time.monotonic() - idle_since > self.idle_timeout_s:
                    return f"idle for more than {self.idle_timeout_s} s"
                continue
            except PeerClosed:
                return "master closed the connection"
            except ProtocolError as exc:
                self.send(error_frame(0, str(exc)))
                continue
            idle_since = time.monotonic()
            if msg_type == STEP:
                if len(body) != STEP_PAYLOAD:
                    self.send(error_frame(0, f"STEP payload must be {STEP_PAYLOAD} bytes, got {len(body)}"))
                    continue
                seq, t, y, v, a, p_P, p_N, T_P, T_N = step_body.unpack_from(body, 0)
                if self.ctl is None:
                    self.send(error_frame(seq, "STEP before HELLO: controller not configured"))
                    continue
                check = t + y + v + a + p_P + p_N + T_P + T_N
                if check - check != 0.0:
                    bad = [nm for nm, x in zip(("t", "y", "v", "a", "p_P", "p_N", "T_P", "T_N"),
                                               (t, y, v, a, p_P, p_N, T_P, T_N)) if not math.isfinite(x)]
                    self.send(error_frame(seq, f"non-finite input {', '.join(bad)}"))
                    continue
                t_start = perf()
                try:
                    outs = self.ctl.step(t, (y, v, a, p_P, p_N, T_P, T_N))
                except Exception as exc:
                    self.send(error_frame(seq, f"controller step failed: {type(exc).__name__}: {exc}"))
                    continue
                compute_us = (perf() - t_start) * 1e-3
                self.out_struct.pack_into(self.out_buf, 0, MAGIC, PROTOCOL_VERSION, OUTPUT, self.out_len,
                                          seq, *outs, compute_us)
                self.send(self.out_buf)
            elif msg_type == HELLO:
                self.hello(bytes(body))
            elif msg_type == BYE:
                return "BYE"
            else:
                name = MSG_NAMES.get(msg_type, "unknown")
                self.send(error_frame(0, f"unexpected message type {msg_type} ({name}) from the master"))


def _listen(address: str):
    family, sockaddr = parse_address(address)
    sock = socket.socket(family, socket.SOCK_STREAM)
    if family == socket.AF_UNIX:
        if os.path.exists(sockaddr):
            os.unlink(sockaddr)
        sock.bind(sockaddr)
        bound = f"unix:{sockaddr}"
    else:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(sockaddr)
        host, port = sock.getsockname()[:2]
        bound = f"tcp:{host}:{port}"
    sock.listen(1)
    return sock, bound


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.serve", description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default=None,
                    help="unix:/path (default: a fresh socket in a temp dir) or tcp:HOST:PORT (loopback by default)")
    ap.add_argument("--parent-pid", type=int, default=None, help="exit when this process is no longer our parent")
    ap.add_argument("--idle-timeout", type=float, default=600.0, help="exit after this many s without a frame")
    ap.add_argument("--accept-timeout", type=float, default=30.0, help="exit if no master connects within this (s)")
    ap.add_argument("--spin-us", type=float, default=200.0, help="busy-poll time before blocking in poll() (µs)")
    ap.add_argument("--forever", action="store_true", help="serve one session after another")
    ap.add_argument("--remove-dir", default=None,
                    help="remove this directory at exit (the master's temp dir, in case the master died)")
    args = ap.parse_args(argv)
    if args.parent_pid is not None:
        _set_parent_death_signal()
        if os.getppid() != args.parent_pid:
            return 0
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    address = args.listen or f"unix:{os.path.join(tempfile.mkdtemp(prefix='ctl-'), 'ctl.sock')}"
    lsock, bound = _listen(address)
    print(f"LISTENING {bound}", flush=True)
    try:
        while True:
            lsock.settimeout(POLL_CHUNK_S)
            waited = 0.0
            while True:
                try:
                    conn, _ = lsock.accept()
                    break
                except socket.timeout:
                    waited += POLL_CHUNK_S
                    if (args.parent_pid is not None and os.getppid() != args.parent_pid) or \
                            (not args.forever and waited > args.accept_timeout):
                        return 0
            if conn.family == socket.AF_INET:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setblocking(False)
            session = Session(conn, args.spin_us, args.idle_timeout, args.parent_pid)
            try:
                reason = session.run()
            except PeerClosed:
                reason = "master closed the connection"
            except TimeoutError:
                reason = "send timed out"
            finally:
                conn.close()
            print(f"controller.serve: session ended: {reason}", file=sys.stderr, flush=True)
            if not args.forever or reason == "parent process gone":
                return 0
    finally:
        lsock.close()
        if bound.startswith("unix:"):
            try:
                os.unlink(bound[5:])
            except OSError:
                pass
        if args.remove_dir:
            import shutil
            shutil.rmtree(args.remove_dir, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
