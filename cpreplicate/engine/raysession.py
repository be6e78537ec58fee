"""Connecting to Ray for the ray executor (cpreplicate.engine.executors): the cluster
RAY_ADDRESS names, checked to answer as Ray's gRPC servers do before Ray is asked (Ray
itself retries for long, and waits forever on a server that is not Ray's), or a local
Ray instance when it is unset.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time

from cpreplicate.errors import BadInput
from cpreplicate.signals import StageInterrupted

RAY_MISSING = ("train.executor 'ray' needs Ray, which is not installed; install the cluster extra "
               "(pip install 'cpreplicate[cluster]') or use --executor local")


@contextlib.contextmanager
def ray_session(interrupt=None):
    """Ray, connected to RAY_ADDRESS's cluster (or a local instance); disconnected after."""
    try:
        import ray
    except ImportError:
        raise BadInput(RAY_MISSING) from None
    if ray.is_initialized():  # the caller connected (a notebook, a test): use that
        yield ray
        return
    address = os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        _check_reachable(address, interrupt)
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                 configure_logging=True)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"RAY_ADDRESS={address}" if address else "a local Ray instance"
        detail = " ".join(str(exc).split())[:200]
        raise BadInput(f"cannot connect to {where} ({detail}); start the cluster (ray start --head) "
                       "and set RAY_ADDRESS to its address, or unset RAY_ADDRESS for a local instance") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_result(ray, ref, what: str):
    """`ray.get(ref)` of a task doing `what` ("shard 3", "job 5"): a BadInput it raised is
    raised here as one (its own message); any other failure is a RuntimeError naming it."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.as_instanceof_cause()
        if isinstance(cause, BadInput):
            raise BadInput(str(cause).splitlines()[-1].split(": ", 1)[-1]) from None
        raise RuntimeError(f"{what} failed on the Ray cluster: {' '.join(str(exc).split())[:300]}") from None
    except ray.exceptions.RayError as exc:  # its worker or node died after every retry
        raise RuntimeError(f"{what} failed on the Ray cluster after its retries: {type(exc).__name__}") from None


# An address must answer as a gRPC (HTTP/2) server does, as Ray's GCS and client server
# are: to the client's connection preface and an empty SETTINGS frame, a SETTINGS frame.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_H2_SETTINGS = 4  # the frame type, the 4th byte of a frame's 9-byte header
CONNECT_SECONDS, ANSWER_SECONDS, POLL_SECONDS = 3.0, 5.0, 0.1


def _check_reachable(address: str, interrupt=None) -> None:
    """A host:port RAY_ADDRESS must accept a connection now and answer as Ray's gRPC servers
    do (Ray itself retries for a long time, and waits forever on a server that is not
    Ray's): BadInput within CONNECT_SECONDS + ANSWER_SECONDS otherwise. `interrupt` (an
    InterruptFlag) is polled meanwhile: a signal ends the wait (StageInterrupted)."""
    hostport = address.removeprefix("ray://")
    if hostport in ("auto", "local") or ":" not in hostport:
        return
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_SECONDS) as sock:
            answer = _h2_answer(sock, interrupt, address)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise BadInput(f"RAY_ADDRESS={address} is unreachable ({reason}); start the cluster there "
                       "(ray start --head) or unset RAY_ADDRESS to use a local Ray instance") from None
    if len(answer) < 9 or answer[3] != _H2_SETTINGS:
        got = "no answer" if not answer else f"answered {answer[:16]!r}"
        raise BadInput(f"RAY_ADDRESS={address} accepts connections but is not a Ray cluster ({got} "
                       f"within {ANSWER_SECONDS:g} s); give the address `ray start --head` printed, "
                       "or unset RAY_ADDRESS to use a local Ray instance")


def _h2_answer(sock: socket.socket, interrupt, address: str) -> bytes:
    """The first bytes (up to a frame header) the server sends after our HTTP/2 preface,
    read in POLL_SECONDS slices so that a signal is honoured at once."""
    sock.sendall(_H2_PREFACE)
    sock.settimeout(POLL_SECONDS)
    answer, deadline = b"", time.monotonic() + ANSWER_SECONDS
    while len(answer) < 9 and time.monotonic() < deadline:
        if interrupt is not None and interrupt.raised:
            raise StageInterrupted(f"interrupted by signal {interrupt.signum} while connecting to "
                                   f"RAY_ADDRESS={address}; nothing was trained", interrupt.signum)
        try:
            chunk = sock.recv(9 - len(answer))
        except socket.timeout:
            continue
        if not chunk:  # closed
            break
        answer += chunk
    return answer
