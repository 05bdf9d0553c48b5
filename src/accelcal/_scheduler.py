"""Reaching a Dask scheduler, and starting a local cluster, without hangs or tracebacks.

`distributed` bounds the TCP connect by its timeout but then waits for the scheduler's
handshake without one (a port that accepts and never answers hangs forever), and reads a
frame length from whatever the peer sends (an HTTP server's answer asks for exabytes).
`check_scheduler` therefore greets a ``tcp://`` scheduler first, within a timeout, and
checks that its first bytes can be Dask's handshake. `interrupts_deferred` holds Ctrl-C
while a local cluster starts: a half-started cluster cannot be closed (its workers are
still starting), and the worker processes started meanwhile keep the signal blocked, so
that a Ctrl-C at the terminal reaches the driver, which closes them, and not each worker.

Dask is imported only when a batch runs.
"""

from __future__ import annotations

import contextlib
import math
import signal
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from ._errors import InputError
from ._hints import Hint, hinted

__all__ = ["TIMEOUT", "check_scheduler", "check_timeout", "interrupts_deferred",
           "quiet_after_interrupt"]

TIMEOUT = 30.0  # s to connect to a scheduler and hear its first answer (Dask's own default)

# Dask's TCP messages begin with their length (8 bytes, native order); a scheduler's first
# message, its handshake, is a few hundred bytes: a length beyond this is not Dask talking
_HANDSHAKE_MAX = 1 << 20
_LENGTH = struct.Struct("Q")
_SHOWN = 40  # characters of a foreign answer quoted in the message


def check_timeout(timeout: Any) -> float:
    """`timeout` as float seconds: a positive finite number."""
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) \
            or not math.isfinite(timeout) or timeout <= 0:
        raise InputError(hinted(Hint("timeout"), " must be a positive number of seconds, got "
                                f"{timeout!r}"))
    return float(timeout)


def check_scheduler(address: str, timeout: float) -> None:
    """Refuse, with the reason, a ``tcp://`` scheduler address that does not answer as a
    Dask scheduler within `timeout` s: nothing listens there, no connection (a firewall,
    a host that is down), a connection that stays silent, or bytes of another protocol.

    Other transports (``tls://``, ``ws://``...) are left to `distributed` (its connect
    timeout applies).
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address)
        if scheme != "tcp":
            return
        host, port = parse_host_port(loc)
    except ValueError as exc:
        raise _unreachable(address, f"not a scheduler address ({exc})") from None
    why = _first_answer(str(host), int(port), timeout)
    if why:
        raise _unreachable(address, why)


def _unreachable(address: str, why: str) -> InputError:
    return InputError(f"cannot reach the Dask scheduler at {address}: " + why
                      + "; start one with `dask scheduler` and give its address "
                      "(tcp://host:8786)")


def _first_answer(host: str, port: int, timeout: float) -> str | None:
    """Why `host:port` is not a Dask scheduler answering within `timeout` s (None: it is)."""
    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except TimeoutError:
        return hinted(f"no connection within {timeout:g} s (the host is down, or a firewall "
                      "drops the packets; to wait longer, give ", Hint("timeout"), ")")
    except ConnectionRefusedError:
        return f"nothing listens at {host}:{port} (connection refused)"
    except socket.gaierror as exc:
        return f"unknown host {host} ({exc.strerror})"
    except OSError as exc:
        return f"cannot connect to {host}:{port} ({exc.strerror or exc})"
    with sock:
        try:
            head = _receive(sock, _LENGTH.size, deadline)
        except TimeoutError:
            return hinted(f"{host}:{port} accepted the connection but sent nothing within "
                          f"{timeout:g} s (not a Dask scheduler, or a stuck one; to wait "
                          "longer, give ", Hint("timeout"), ")")
        except OSError as exc:
            return f"the connection to {host}:{port} failed ({exc.strerror or exc})"
        if len(head) < _LENGTH.size:
            return f"{host}:{port} closed the connection without answering as Dask does"
        (length,) = _LENGTH.unpack(head)
        if not 0 < length <= _HANDSHAKE_MAX:
            return f"{host}:{port} does not speak Dask's protocol{_quoted(sock, head)}"
    return None


def _receive(sock: socket.socket, n: int, deadline: float) -> bytes:
    """Up to `n` bytes (fewer when the peer closes); TimeoutError past `deadline`."""
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        block = sock.recv(n - len(data))
        if not block:
            break
        data += block
    return data


def _quoted(sock: socket.socket, head: bytes) -> str:
    """`` (it sent 'HTTP/1.1 400 Bad Request')`` when the peer's first line is text."""
    with contextlib.suppress(OSError):
        sock.settimeout(0.2)
        head += sock.recv(_SHOWN)
    line = head.split(b"\n")[0].strip()[:_SHOWN].decode("latin-1")
    return f" (it sent {line!r})" if line and line.isprintable() else ""


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT (Ctrl-C) until the block ends, then raise `KeyboardInterrupt` if one
    came (or call the handler there was). Threads and processes started in the block keep
    the signal blocked (they inherit the mask): later, only the main thread receives it,
    and worker processes leave it to this one (which closes them).

    Does nothing off the main thread and where signals cannot be blocked (Windows).
    """
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    # multiprocessing's resource tracker, started by the first process a thread starts,
    # unblocks SIGINT in that thread when it is up: start it here, before blocking
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    came: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda signum, frame: came.append(signum))
    previous = mask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if signal.SIGINT in signal.sigpending():  # sent while blocked: take it here
            signal.sigwait({signal.SIGINT})
            came.append(signal.SIGINT)
        mask(signal.SIG_SETMASK, previous)
        signal.signal(signal.SIGINT, handler)
    if came:
        _deliver(handler)


def _deliver(handler: Any) -> None:
    """What SIGINT does under `handler` (the default: `KeyboardInterrupt`)."""
    if callable(handler):
        handler(signal.SIGINT, None)
    elif handler != signal.SIG_IGN:
        raise KeyboardInterrupt



@contextlib.contextmanager
def quiet_after_interrupt() -> Iterator[Callable[[BaseException], None]]:
    """Yield ``hush(exc)``: for an interrupt (Ctrl-C, SIGTERM: not an `Exception`) it
    keeps `distributed`'s warnings in this process quiet until the block ends, while what
    was opened in it closes (workers still busy are killed, as asked: their log lines say
    nothing new). The level comes back at the end."""
    import logging

    log = logging.getLogger("distributed")
    level = log.level

    def hush(exc: BaseException) -> None:
        if not isinstance(exc, Exception):
            log.setLevel(logging.ERROR)

    try:
        yield hush
    finally:
        log.setLevel(level)
