"""Joining a Ray cluster, shared by the stages that run on one: ``sweep --backend ray`` and ``zoo
build --backend ray``.  It sits below both, so neither imports the other (tests/test_floors.py)."""

from __future__ import annotations

import socket
from typing import Optional

from concordctl.errors import ConcordError


def first_line(text: str) -> str:
    """The first non-empty line of an error's text (a worker's traceback, Ray's long messages)."""
    lines = [l.strip() for l in str(text).strip().splitlines() if l.strip()]
    return lines[0] if lines else "(no message)"


def _split_address(address: str) -> tuple[str, int]:
    host, _, port = address.rpartition(":")
    if host.startswith("ray://"):
        host = host[len("ray://"):]
    if not host or not port.isdigit():
        raise ConcordError(f"--address {address!r}: write auto, or HOST:PORT (e.g. 10.0.0.1:6379)")
    return host, int(port)


def _answers_grpc(target: str, timeout_s: float) -> bool:
    """Whether a gRPC (HTTP/2) server answers at ``target``: a Ray head's GCS does at once; a port
    held by anything else (or by a process that accepts and says nothing) does not, and
    ``ray.init`` would wait there for minutes."""
    import grpc

    channel = grpc.insecure_channel(target)
    try:
        grpc.channel_ready_future(channel).result(timeout=timeout_s)
        return True
    except grpc.FutureTimeoutError:
        return False
    finally:
        channel.close()


def connect(address: Optional[str], timeout_s: float = 5.0) -> None:
    """``ray.init``: a new in-process cluster without an address, else the cluster at ``address``
    (``auto``: the one this machine's ``ray start`` made).  An address that does not answer gives
    one error within twice ``timeout_s``: a TCP connection is tried first, then a gRPC handshake
    (a port that answers TCP but is not Ray's)."""
    try:
        import ray
    except ImportError:
        raise ConcordError("--backend ray needs Ray: pip install 'concordctl[cluster]' (or pip install 'ray[default]')") \
            from None
    if address not in (None, "auto"):
        host, port = _split_address(address)
        try:
            socket.create_connection((host, port), timeout=timeout_s).close()
        except OSError as exc:
            raise ConcordError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); start "
                               "one with `ray start --head` on that machine, or check the host and port") from None
        if not _answers_grpc(f"{host}:{port}", timeout_s):
            raise ConcordError(f"--address {address}: something listens there but it is not a Ray cluster (no gRPC "
                               f"answer within {timeout_s:g} s); give the head's GCS port (`ray start --head "
                               "--port 6379` listens on 6379), or check the host and port") from None
    if ray.is_initialized():
        return
    kwargs = dict(log_to_driver=False, logging_level="warning", configure_logging=True)
    if address is None:
        try:
            ray.init(include_dashboard=False, **kwargs)
        except Exception as exc:
            raise ConcordError(f"--backend ray: could not start a local Ray instance ({first_line(str(exc))})") from None
        return
    try:
        ray.init(address=address, **kwargs)
    except Exception as exc:
        raise ConcordError(f"--address {address}: could not connect to Ray ({first_line(str(exc))})") from None
